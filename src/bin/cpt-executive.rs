//! The `cpt-executive` daemon (code in `cpt_executive::daemon`).

fn main() -> std::process::ExitCode {
    cpt_executive::daemon::main()
}

//! The `cpt-sim` daemon (code in `cpt_simulator::daemon`).

fn main() -> std::process::ExitCode {
    cpt_simulator::daemon::main()
}

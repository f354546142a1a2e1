//! The `cpt-watchdog` daemon (code in `cpt_executive::watchdog_daemon`).

fn main() -> std::process::ExitCode {
    cpt_executive::watchdog_daemon::main()
}

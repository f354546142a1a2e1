//! The `cpt-sensors` daemon (code in `cpt_sensors::daemon`).

fn main() -> std::process::ExitCode {
    cpt_sensors::daemon::main()
}

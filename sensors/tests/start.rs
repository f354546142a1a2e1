//! The `cpt-sensors` binary refuses a mission file it cannot read, by name.
//! (This test is also what makes `cargo test --workspace` build the
//! binary that the stack tests in `tests/` start.)

#[test]
fn a_mission_file_that_cannot_be_read_is_refused_by_name() {
    cpt_testkit::daemon_refuses_unreadable_mission(env!("CARGO_BIN_EXE_cpt-sensors"));
}

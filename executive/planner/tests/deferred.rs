//! The map's deferred work gives the same mission whether the executive
//! runs it after sending each command (`post_step`) or leaves it to the
//! start of the next tick (lockstep simulation): every command and every
//! event, bit for bit.

use cpt_planner::scripted::{CorridorPlume, ScriptedMission};
use cpt_planner::{Event, Planner, V2};
use cpt_protocol::{MissionConfig, Nanos};

#[test]
fn post_step_after_each_command_changes_nothing_but_when_the_work_is_done() {
    let path = cpt_testkit::config_dir().join("mission.toml");
    let cfg = MissionConfig::load(&path).unwrap();
    assert!(cfg.map.is_some());
    let mut plume = CorridorPlume::new(V2::new(-100.0, 25.0), 135.0, 5);
    plume.gaps[0] = (60.0, 72.0);
    let mut m = ScriptedMission::new(&cfg, Some(plume), V2::zeros());
    let mut eager = Planner::new(&cfg).unwrap();
    let mut lazy = Planner::new(&cfg).unwrap();
    let mut estimates = 0;
    let mut ticks = 0;
    while m.t < Nanos::from_secs_f64(cfg.mission.time_limit_s) {
        let o = m.observe();
        let a = eager.step(&o);
        eager.post_step();
        let b = lazy.step(&o);
        assert_eq!(
            (
                a.command.heading_deg.to_bits(),
                a.command.speed_mps.to_bits()
            ),
            (
                b.command.heading_deg.to_bits(),
                b.command.speed_mps.to_bits()
            ),
            "tick {ticks}"
        );
        assert_eq!(a.events.as_slice(), b.events.as_slice(), "tick {ticks}");
        estimates += a
            .events
            .as_slice()
            .iter()
            .filter(|e| matches!(e, Event::MapEstimate { .. }))
            .count();
        ticks += 1;
        if m.step_with(&o).output.behavior.is_terminal() {
            break;
        }
    }
    assert!(estimates > 50, "{estimates} map estimates in {ticks} ticks");
    assert_eq!(eager.declared(), lazy.declared());
}

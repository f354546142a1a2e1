//! Logging allocates nothing on the control loop's thread: a counting
//! global allocator watches 10 000 ticks of a scripted mission pushed into
//! the mission log (samples, commands, events, status).

use cpt_planner::scripted::{CorridorPlume, ScriptedMission};
use cpt_planner::V2;
use cpt_protocol::MissionConfig;

#[global_allocator]
static GLOBAL: cpt_testkit::CountingAlloc = cpt_testkit::CountingAlloc;

#[test]
fn logging_a_tick_from_a_control_loop_allocates_nothing() {
    use cpt_missionlog::{
        CommandKind, CommandRecord, Entry, LogMeta, LogWriter, Overflow, SampleRecord,
    };
    use cpt_protocol::wire::StatusMsg;

    let path = cpt_testkit::config_dir().join("mission.toml");
    let cfg = MissionConfig::load(&path).unwrap();
    let mut plume = CorridorPlume::new(V2::new(-100.0, 25.0), 135.0, 11);
    plume.gaps[0] = (60.0, 72.0);
    let mut mission = ScriptedMission::new(&cfg, Some(plume), V2::zeros());
    let dir = std::env::temp_dir().join(format!("cpt-noalloc-log-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = LogWriter::create(&dir.join("m.mcap"), &LogMeta::default(), Overflow::Drop).unwrap();
    let mut status = StatusMsg::default();
    let mut map_feed = cpt_missionlog::MapGridFeed::default();
    let mut maps = 0;
    let ((), allocations) = cpt_testkit::allocations_during(|| {
        for _ in 0..10_000 {
            let tick = mission.step();
            let t_ns = tick.t.0;
            let sample = cpt_protocol::sample::SensorSample {
                seq: t_ns / 1000,
                t_ns,
                ..Default::default()
            };
            log.push(Entry::Sample(SampleRecord {
                stamp_ns: t_ns,
                sample,
            }));
            log.push(Entry::Command(CommandRecord {
                t_ns,
                stamp_ns: t_ns,
                sample_seq: sample.seq,
                heading_deg: tick.output.command.heading_deg,
                speed_mps: tick.output.command.speed_mps,
                altitude_m: tick.output.command.altitude_m,
                kind: CommandKind::Planner,
            }));
            cpt_missionlog::push_events(&log, t_ns, &tick.output, &mission.planner);
            cpt_missionlog::update_status(&mut status, &mission.planner, &tick.output);
            log.push(Entry::Status(status));
            mission.planner.post_step();
            maps += usize::from(
                map_feed
                    .update(&mission.planner, t_ns, Some(&log))
                    .is_some(),
            );
        }
    });
    assert!(maps > 0, "the scripted mission's map took no reading");

    assert_eq!(
        allocations, 0,
        "allocations on the loop's thread while logging 10 000 ticks"
    );
    let written = log.finish().unwrap();
    assert!(written.messages > 0);
    let _ = std::fs::remove_dir_all(&dir);
}

//! `cpt`: the operator's tool.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use std::time::Instant;

use clap::{Parser, Subcommand};
use cpt::lockstep::{self, Outcome, Record};
use cpt::plot;
use cpt::report::Summary;
use cpt_simulator::Scenario;
use cpt_executive::planner::geometry::Rect;
use cpt_executive::scripted::{CorridorPlume, EventTally, ScriptedMission};
use cpt_executive::{Behavior, V2};
use cpt_protocol::geo::format_dm;
use cpt_protocol::{MissionConfig, Nanos};

/// Exit status for a mission file that was read but is not acceptable.
const EXIT_INVALID: u8 = 2;

#[derive(Parser)]
#[command(
    name = "cpt",
    version,
    about = "Chemical plume tracing mission executive: operator tool"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Validate a mission file without starting anything.
    Check {
        /// Mission file (TOML).
        file: PathBuf,
    },
    /// Run one simulated mission, planner and world lockstep in one process,
    /// as fast as the machine allows; writes summary.json and trajectory.png.
    Sim {
        #[arg(long, default_value = "config/mission.toml")]
        config: PathBuf,
        /// Scenario file layered over the mission (flow, plume, instruments).
        #[arg(long, default_value = "config/scenarios/default.toml")]
        scenario: PathBuf,
        /// World seed (default: the scenario's, else 1).
        #[arg(long)]
        seed: Option<u64>,
        /// Output directory.
        #[arg(long, default_value = "out/sim")]
        out: PathBuf,
    },
    /// Fly the planner against a scripted corridor plume with a kinematic
    /// vehicle and report what it did.
    Demo {
        #[arg(long, default_value = "config/mission.toml")]
        config: PathBuf,
        /// Seed of the corridor's dropouts.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Flow direction (compass degrees, toward).
        #[arg(long, default_value_t = 135.0)]
        flow_deg: f64,
        /// Write the trajectory as CSV here.
        #[arg(long)]
        csv: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Cmd::Check { file } => check(&file),
        Cmd::Sim {
            config,
            scenario,
            seed,
            out,
        } => sim(&config, &scenario, seed, &out),
        Cmd::Demo {
            config,
            seed,
            flow_deg,
            csv,
        } => demo(&config, seed, flow_deg, csv.as_deref()),
    }
}

fn load(path: &Path) -> Result<MissionConfig, ExitCode> {
    MissionConfig::load(path).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(EXIT_INVALID)
    })
}

fn check(file: &Path) -> ExitCode {
    match load(file) {
        Ok(cfg) => {
            println!("ok: {}: {}", file.display(), cfg.summary());
            ExitCode::SUCCESS
        }
        Err(code) => code,
    }
}

fn sim(config: &Path, scenario_path: &Path, seed: Option<u64>, out: &Path) -> ExitCode {
    let cfg = match load(config) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let scenario = match Scenario::load_for(scenario_path, &cfg) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_INVALID);
        }
    };
    let seed = seed.or(scenario.seed).unwrap_or(1);
    if let Err(e) = std::fs::create_dir_all(out) {
        eprintln!("error: {}: cannot create the output directory: {e}", out.display());
        return ExitCode::FAILURE;
    }
    let wall = Instant::now();
    let record = Record {
        trajectory: true,
        stream: false,
    };
    let run = match lockstep::run(&cfg, &scenario, seed, record) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_INVALID);
        }
    };
    let wall_s = wall.elapsed().as_secs_f64();
    let summary = Summary::new(
        &run,
        &cfg.frame(),
        &cfg.mission.name,
        &scenario_path.display().to_string(),
        wall_s,
    );
    summary.print();
    let json = out.join("summary.json");
    let text = serde_json::to_string_pretty(&summary).unwrap_or_default();
    if let Err(e) = std::fs::write(&json, text + "\n") {
        eprintln!("error: {}: cannot write: {e}", json.display());
        return ExitCode::FAILURE;
    }
    let png = out.join("trajectory.png");
    let title = format!(
        "{} / {} seed {}: {}",
        cfg.mission.name,
        scenario_path.file_stem().map_or(String::new(), |s| s.to_string_lossy().into_owned()),
        seed,
        run.outcome.name()
    );
    if let Err(e) = plot::trajectory(&run, &cfg.oparea, &title, &png) {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    if !plot::fonts_available() {
        eprintln!("warning: no DejaVu/Liberation font found: trajectory.png has no labels (install fonts-dejavu-core)");
    }
    println!("  wrote {} and {}", json.display(), png.display());
    if run.outcome == Outcome::Declared {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

fn demo(config: &Path, seed: u64, flow_deg: f64, csv: Option<&Path>) -> ExitCode {
    let cfg = match load(config) {
        Ok(c) => c,
        Err(code) => return code,
    };
    if !flow_deg.is_finite() {
        eprintln!("error: --flow-deg ({flow_deg}) must be a finite compass direction");
        return ExitCode::from(EXIT_INVALID);
    }
    // The corridor starts upflow of the OpArea's centre, well inside the
    // area, and runs downflow across it.
    let (cx, cy) = cfg.oparea.center();
    let centre = V2::new(cx, cy);
    let (e, n) = cpt_protocol::angle::unit_of_compass_deg(flow_deg);
    let up = -V2::new(e, n);
    let (_, room) = Rect::of(&cfg.oparea).shrunk(15.0).chord(centre, up);
    let source = centre + up * (0.8 * room.max(0.0));
    let mut plume = CorridorPlume::new(source, flow_deg, seed);
    plume.gaps[0] = (60.0, 72.0);
    let truth = plume.upflow_end();
    let mut mission = ScriptedMission::new(&cfg, Some(plume), V2::zeros());
    let mut tally = EventTally::default();
    let mut time_in = [0.0f64; Behavior::ALL.len()];
    let mut rows = String::from("t_s,x_m,y_m,behavior,heading_deg,speed_mps,detection\n");
    let dt = mission.dt.as_secs_f64();
    let limit = Nanos::from_secs_f64(cfg.mission.time_limit_s * 2.0);
    let end = mission.run(limit, |t| {
        tally.add(&t.output);
        time_in[t.output.behavior as usize] += dt;
        let det = t
            .output
            .events
            .as_slice()
            .iter()
            .any(|e| matches!(e, cpt_executive::Event::Detection { .. }));
        rows.push_str(&format!(
            "{:.1},{:.2},{:.2},{},{:.2},{:.2},{}\n",
            t.t.as_secs_f64(),
            t.p.x,
            t.p.y,
            t.output.behavior.name(),
            t.output.command.heading_deg,
            t.output.command.speed_mps,
            u8::from(det)
        ));
    });
    println!(
        "scripted corridor plume toward {flow_deg} deg, seed {seed}: ended in {}",
        end.name()
    );
    println!(
        "  detections {}  declaration points {}  cloverleaves {}  cage overrides {}",
        tally.detections, tally.declaration_points, tally.cloverleaves, tally.cage_overrides
    );
    for b in Behavior::ALL {
        if time_in[b as usize] > 0.0 {
            println!("  {:<12} {:7.1} s", b.name(), time_in[b as usize]);
        }
    }
    let list: Vec<String> = mission
        .planner
        .declaration_list()
        .iter()
        .map(|p| format!("({:.1}, {:.1}) at {:.1} m", p.at.x, p.at.y, p.along_m))
        .collect();
    println!("  declaration list, most upflow first: {}", list.join("; "));
    let frame = cfg.frame();
    match tally.declared {
        Some(d) => println!(
            "  declared ({:.1}, {:.1}) m = {}; corridor's upflow end ({:.1}, {:.1}) m; error {:.1} m",
            d.x,
            d.y,
            format_dm(frame.to_geodetic(d.x, d.y)),
            truth.x,
            truth.y,
            (d - truth).norm()
        ),
        None => println!("  no declaration"),
    }
    if let Some(path) = csv {
        if let Err(e) = std::fs::write(path, rows) {
            eprintln!("error: {}: cannot write: {e}", path.display());
            return ExitCode::FAILURE;
        }
        println!("  trajectory written to {}", path.display());
    }
    if tally.declared.is_some() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

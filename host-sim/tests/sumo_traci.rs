//! TraCI co-simulation against the real SUMO, and the same run replayed from its FCD trace.

mod sumo_common;

use std::path::Path;
use std::process::Command;

use civs_sim::config::{RunConfig, TrafficKind};
use civs_sim::sumo::net::read_net_info;
use civs_sim::sumo::trips::write_random_trips;
use civs_sim::sumo::{FcdOptions, FcdTraffic, SumoOptions, TraciTraffic, TripSpec, DEFAULT_AHEAD};
use civs_sim::world::{Agent, AgentKind, Map, TrafficSource};

const DT: f32 = 0.1;
const STEPS: usize = 200;

fn spec() -> TripSpec {
    TripSpec {
        connected: 30,
        buses: 2,
        trucks: 2,
        bicycles: 3,
        pedestrians: 3,
        duration_s: 20.0,
        depart_interval_s: 0.2,
    }
}

fn record(source: &mut dyn TrafficSource, steps: usize) -> Vec<Vec<Agent>> {
    (0..steps)
        .map(|k| {
            source
                .step(DT)
                .unwrap_or_else(|e| panic!("step {k}: {e}"))
                .to_vec()
        })
        .collect()
}

fn angle_diff(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(std::f32::consts::TAU);
    d.min(std::f32::consts::TAU - d)
}

#[test]
fn traci_and_fcd_give_the_same_road_users_tick_by_tick() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let routes = dir.path().join("trips.rou.xml");
    write_random_trips(&read_net_info(&net, None).unwrap(), &spec(), 7, &routes).unwrap();

    // Live over TraCI.
    let mut opts = SumoOptions::new(&net);
    opts.routes = vec![routes.clone()];
    opts.seed = 7;
    opts.install = Some(install.clone());
    let mut traci = TraciTraffic::launch(&opts).unwrap();
    assert!(
        traci.describe().starts_with("sumo-traci 1."),
        "{}",
        traci.describe()
    );
    let live = record(&mut traci, STEPS);
    drop(traci);

    // The same scenario, written as an FCD trace by a plain SUMO run.
    let fcd = dir.path().join("fcd.xml");
    let out = Command::new(&install.sumo)
        .arg("-n")
        .arg(&net)
        .arg("-r")
        .arg(&routes)
        .args([
            "--step-length",
            "0.1",
            "--seed",
            "7",
            "--no-step-log",
            "true",
            "--end",
            "20",
        ])
        .arg("--fcd-output")
        .arg(&fcd)
        // SUMO's default of 2 decimals puts positions up to 5 mm off; 6 makes them agree.
        .args(["--fcd-output.acceleration", "true", "--precision", "6"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "sumo: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut replay =
        FcdTraffic::open(&fcd, &FcdOptions::with_route_files(&[&routes]).unwrap()).unwrap();
    let traced = record(&mut replay, STEPS);

    let mut compared = 0;
    for (k, (a, b)) in live.iter().zip(&traced).enumerate() {
        assert_eq!(
            a.len(),
            b.len(),
            "tick {k}: {} live vs {} traced road users",
            a.len(),
            b.len()
        );
        for (x, y) in a.iter().zip(b) {
            let ctx = format!("tick {k}, agent {}", x.id);
            assert_eq!((x.id, x.kind), (y.id, y.kind), "{ctx}");
            // FCD writes 6 decimals (`--precision 6`); we keep f32 (about 1e-5 m at 200 m).
            assert!(
                (x.pose.x - y.pose.x).abs() <= 1e-4 && (x.pose.y - y.pose.y).abs() <= 1e-4,
                "{ctx}: {x:?} vs {y:?}"
            );
            assert!(
                angle_diff(x.pose.heading, y.pose.heading) <= 1e-5,
                "{ctx}: {x:?} vs {y:?}"
            );
            // Vehicles' accelerations are SUMO's; persons' come from the speed difference, where
            // the speeds' rounding of 5e-7 m/s becomes up to 1e-5 m/s².
            assert!(
                (x.speed - y.speed).abs() <= 1e-5
                    && (x.acceleration - y.acceleration).abs() <= 1e-4,
                "{ctx}: {x:?} vs {y:?}"
            );
            assert!(
                (x.length - y.length).abs() < 1e-6 && (x.width - y.width).abs() < 1e-6,
                "{ctx}: {x:?} vs {y:?}"
            );
            compared += 1;
        }
    }
    // Everyone departed by 40 × 0.2 s = 8 s; the last tick has them all (none arrives in 20 s).
    let last = &live[STEPS - 1];
    let count = |kind| last.iter().filter(|a| a.kind == kind).count();
    assert_eq!(
        [
            count(AgentKind::ConnectedCar),
            count(AgentKind::Bus),
            count(AgentKind::Truck),
            count(AgentKind::Bicycle),
            count(AgentKind::Pedestrian)
        ],
        [30, 2, 2, 3, 3]
    );
    let car = last
        .iter()
        .find(|a| a.kind == AgentKind::ConnectedCar)
        .unwrap();
    assert!((car.length - 4.54).abs() < 1e-6 && (car.width - 1.76).abs() < 1e-6);
    assert!(compared > 40 * 100, "compared only {compared} states");
    // The trace ends where SUMO stopped.
    assert!(replay.step(DT).is_err());

    // Independent of both readers sharing one conversion: a vehicle driving straight moves
    // along its converted heading (SUMO's angle is clockwise from north, ours counter-clockwise
    // from east), by about speed × 0.1 s.
    let mut straight = 0;
    for (now, next) in live.iter().zip(live.iter().skip(1)) {
        for a in now
            .iter()
            .filter(|a| a.kind != AgentKind::Pedestrian && a.speed > 3.0)
        {
            let Some(b) = next.iter().find(|b| b.id == a.id) else {
                continue;
            };
            if angle_diff(a.pose.heading, b.pose.heading) > 1e-3 {
                continue;
            }
            let (dx, dy) = (b.pose.x - a.pose.x, b.pose.y - a.pose.y);
            assert!(
                angle_diff(dy.atan2(dx), a.pose.heading) < 0.02,
                "agent {} moves at {} but heads {}",
                a.id,
                dy.atan2(dx),
                a.pose.heading
            );
            let step = (dx * dx + dy * dy).sqrt();
            assert!(
                (step - 0.05 * (a.speed + b.speed)).abs() < 0.05,
                "agent {} moved {step} m at {} m/s",
                a.id,
                a.speed
            );
            straight += 1;
        }
    }
    assert!(straight > 1000, "only {straight} straight moves checked");
}

/// `metrics.json` without `wall_seconds`, and `ticks.csv`, of a 20 s run on `traffic`.
fn run_outputs(
    config: &RunConfig,
    map: &Map,
    traffic: TraciTraffic,
    dir: &Path,
) -> (String, Vec<u8>) {
    let r = civs_sim::sim::run_in_world(config, map, Box::new(traffic), &mut |_, _| {}).unwrap();
    assert!(!r.report.ended_early);
    civs_sim::sim::write_outputs(dir, config, &r.rows, &r.report).unwrap();
    let metrics = std::fs::read_to_string(dir.join("metrics.json")).unwrap();
    let kept: Vec<&str> = metrics
        .lines()
        .filter(|l| !l.trim_start().starts_with("\"wall_seconds\""))
        .collect();
    (
        kept.join("\n"),
        std::fs::read(dir.join("ticks.csv")).unwrap(),
    )
}

#[test]
fn running_ahead_gives_the_lock_step_results_bit_for_bit() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let routes = dir.path().join("trips.rou.xml");
    let info = read_net_info(&net, None).unwrap();
    write_random_trips(&info, &spec(), 11, &routes).unwrap();
    let mut config = RunConfig {
        traffic: TrafficKind::Sumo,
        vehicles: 30,
        duration: 20.0,
        seed: 11,
        ..RunConfig::default()
    };
    config.net = Some(net.clone());
    config.routes = Some(routes.clone());
    let launch = |ahead: usize| {
        let mut opts = SumoOptions::new(&net);
        opts.routes = vec![routes.clone()];
        opts.seed = 11;
        opts.install = Some(install.clone());
        opts.ahead = ahead;
        opts.max_steps = Some(u64::from(config.ticks()));
        TraciTraffic::launch(&opts).unwrap()
    };
    // The agents themselves, tick by tick: newcomers' first values come with the next step's
    // request when running ahead, from an exchange of their own in lock-step.
    let lock_step = record(&mut launch(0), STEPS);
    let ahead = record(&mut launch(DEFAULT_AHEAD), STEPS);
    assert_eq!(lock_step, ahead);
    assert!(
        lock_step[STEPS - 1].len() >= 35,
        "{}",
        lock_step[STEPS - 1].len()
    );
    // And the run's files, byte for byte but for the wall time.
    let (a, b) = (dir.path().join("lock-step"), dir.path().join("ahead"));
    let lock_step = run_outputs(&config, &info.map, launch(0), &a);
    let ahead = run_outputs(&config, &info.map, launch(DEFAULT_AHEAD), &b);
    assert!(
        lock_step.0 == ahead.0,
        "metrics.json differs:\n{}\n{}",
        lock_step.0,
        ahead.0
    );
    assert!(lock_step.1 == ahead.1, "ticks.csv differs");
    // A deeper queue, or one tick, changes nothing either.
    let c = dir.path().join("one");
    assert!(run_outputs(&config, &info.map, launch(1), &c) == lock_step);
}

#[test]
fn sumo_running_ahead_stops_at_the_step_limit() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let fcd = dir.path().join("fcd.xml");
    let mut opts = SumoOptions::new(&net);
    opts.install = Some(install);
    opts.trips = TripSpec {
        connected: 5,
        duration_s: 30.0,
        ..TripSpec::default()
    };
    opts.max_steps = Some(25);
    opts.extra_args = vec!["--fcd-output".into(), fcd.display().to_string()];
    let mut traci = TraciTraffic::launch(&opts).unwrap();
    for _ in 0..25 {
        traci.step(DT).unwrap();
    }
    let err = traci.step(DT).unwrap_err().to_string();
    assert!(err.contains("the 25 steps asked for are done"), "{err}");
    drop(traci);
    // SUMO's own output covers exactly the 25 steps (times 0.00 … 2.40), not what a queue could
    // have run ahead.
    let text = std::fs::read_to_string(&fcd).unwrap();
    assert_eq!(text.matches("<timestep ").count(), 25, "{text}");
}

fn kill_9(pid: u32) {
    let status = Command::new("kill")
        .args(["-9", &pid.to_string()])
        .status()
        .unwrap();
    assert!(status.success());
}

#[test]
fn a_killed_sumo_stops_the_run_with_sumo_exited() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let mut opts = SumoOptions::new(&net);
    opts.install = Some(install);
    opts.trips = TripSpec {
        connected: 10,
        duration_s: 30.0,
        ..TripSpec::default()
    };
    opts.work_dir = Some(dir.path().to_path_buf());
    let mut traci = TraciTraffic::launch(&opts).unwrap();
    for _ in 0..20 {
        traci.step(DT).unwrap();
    }
    // Generated trips: 10 connected cars departing every 0.1 s, all in by tick 10.
    assert_eq!(traci.step(DT).unwrap().len(), 10);
    kill_9(traci.sumo_pid());
    // SUMO ran up to DEFAULT_AHEAD ticks ahead: those come first, then the error.
    let err = (0..=DEFAULT_AHEAD + 1)
        .find_map(|_| traci.step(DT).err())
        .expect("the run stops")
        .to_string();
    assert!(
        err.contains("SUMO exited (killed by signal 9 (SIGKILL)) during simulationStep (0x02)"),
        "{err}"
    );
}

#[test]
fn a_sumo_that_rejects_its_routes_reports_its_exit_status_and_stderr() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let routes = dir.path().join("bad.rou.xml");
    std::fs::write(
        &routes,
        "<routes>\n    <trip id=\"v\" depart=\"0\" from=\"nowhere\" to=\"A0B0\"/>\n</routes>\n",
    )
    .unwrap();
    let mut opts = SumoOptions::new(&net);
    opts.install = Some(install);
    opts.routes = vec![routes];
    let err = TraciTraffic::launch(&opts)
        .err()
        .expect("SUMO must refuse an unknown edge")
        .to_string();
    // SUMO may die before or just after accepting the connection: either phase is named.
    assert!(
        err.starts_with("SUMO exited (exit status: 1) during "),
        "{err}"
    );
    assert!(err.contains("nowhere"), "{err}");
}

#[test]
fn a_missing_route_file_is_refused_before_sumo_starts() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let mut opts = SumoOptions::new(&net);
    opts.install = Some(install);
    opts.routes = vec![Path::new("does-not-exist.rou.xml").to_path_buf()];
    let err = TraciTraffic::launch(&opts)
        .err()
        .expect("a missing file must fail")
        .to_string();
    assert!(
        err.starts_with("cannot read does-not-exist.rou.xml: "),
        "{err}"
    );
}

#[test]
fn the_sumo_child_is_the_sumo_binary_and_is_gone_after_drop() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let mut opts = SumoOptions::new(&net);
    opts.install = Some(install);
    opts.trips = TripSpec {
        connected: 3,
        duration_s: 5.0,
        ..TripSpec::default()
    };
    let mut traci = TraciTraffic::launch(&opts).unwrap();
    traci.step(DT).unwrap();
    let pid = traci.sumo_pid();
    let proc_dir = std::path::PathBuf::from(format!("/proc/{pid}"));
    // The child is SUMO itself, not a launcher script that would orphan it when killed.
    let exe = std::fs::read_link(proc_dir.join("exe")).unwrap();
    assert!(
        exe.file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("sumo"),
        "child runs {}",
        exe.display()
    );
    drop(traci);
    assert!(!proc_dir.exists(), "SUMO (pid {pid}) still runs after drop");
}

/// Distance from point `p` to segment `ab`.
fn point_segment(p: (f32, f32), a: (f32, f32), b: (f32, f32)) -> f32 {
    let (abx, aby) = (b.0 - a.0, b.1 - a.1);
    let len2 = abx * abx + aby * aby;
    let t = if len2 > 0.0 {
        (((p.0 - a.0) * abx + (p.1 - a.1) * aby) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((p.0 - a.0 - t * abx).powi(2) + (p.1 - a.1 - t * aby).powi(2)).sqrt()
}

#[test]
fn an_irregular_random_network_works_end_to_end() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = dir.path().join("rand.net.xml");
    let out = Command::new(sumo_common::tool(&install, "netgenerate"))
        .args(["--rand", "--rand.iterations", "60", "--seed", "3", "-o"])
        .arg(&net)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "netgenerate: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let map = civs_sim::sumo::read_net(&net, None).unwrap();
    // 60 random nodes, all priority junctions (dead ends are not junctions).
    assert!(
        map.junctions.len() >= 40 && map.junctions.len() <= 60,
        "{} junctions",
        map.junctions.len()
    );
    assert!(
        map.obstacles.len() > 50,
        "{} occluders",
        map.obstacles.len()
    );
    // No occluder corner lies on a lane (closer to its centre line than half its width).
    for o in &map.obstacles {
        for &p in &o.outline {
            for lane in &map.lanes {
                for w in lane.shape.windows(2) {
                    assert!(
                        point_segment(p, w[0], w[1]) >= lane.width * 0.5,
                        "occluder corner {p:?} on lane {}",
                        lane.id
                    );
                }
            }
        }
    }
    // Random trips on it (some may be unroutable: SUMO drops those), driven over TraCI.
    let mut opts = SumoOptions::new(&net);
    opts.install = Some(install);
    opts.trips = TripSpec {
        connected: 20,
        duration_s: 10.0,
        ..TripSpec::default()
    };
    let mut traci = TraciTraffic::launch(&opts).unwrap();
    let ((x0, y0), (x1, y1)) = map.bounds;
    let mut seen = 0;
    for _ in 0..100 {
        for a in traci.step(DT).unwrap() {
            assert!(
                a.pose.x >= x0 - 5.0
                    && a.pose.x <= x1 + 5.0
                    && a.pose.y >= y0 - 5.0
                    && a.pose.y <= y1 + 5.0,
                "{a:?} outside {:?}",
                map.bounds
            );
            seen += 1;
        }
    }
    assert!(seen > 20 * 50, "only {seen} agent-ticks");
}

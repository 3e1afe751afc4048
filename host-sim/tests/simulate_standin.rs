//! The simulation loop on a hand-built road (tests/common): determinism (twice, and on one
//! versus two threads), protocols side by side, a vehicle leaving, and the files a run writes.

mod common;

use civs_sim::config::RunConfig;
use civs_sim::protocols::ProtocolKind;
use civs_sim::sim::{run_in_world, write_outputs, RunResult};

use common::{open_map, RoadTraffic};

fn config(protocol: ProtocolKind) -> RunConfig {
    RunConfig {
        vehicles: 12,
        duration: 5.0,
        protocol,
        seed: 7,
        ..RunConfig::default()
    }
}

fn run(config: &RunConfig) -> RunResult {
    let map = open_map();
    run_in_world(
        config,
        &map,
        Box::new(RoadTraffic::new(12, 3, 20)),
        &mut |_, _| {},
    )
    .unwrap()
}

fn without_wall_time(mut r: RunResult) -> RunResult {
    r.report.wall_seconds = 0.0;
    r
}

#[test]
fn same_seed_same_run_and_threads_do_not_matter() {
    let c = config(ProtocolKind::Periodic);
    let a = without_wall_time(run(&c));
    let b = without_wall_time(run(&c));
    assert_eq!(a.report, b.report);
    assert_eq!(a.rows, b.rows);
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let c1 = one_thread.install(|| without_wall_time(run(&c)));
    assert_eq!(a.report, c1.report);
    assert_eq!(a.rows, c1.rows);
    // A different seed draws different detections.
    let other = without_wall_time(run(&RunConfig { seed: 8, ..c }));
    assert_ne!(a.rows, other.rows);
}

#[test]
fn periodic_run_counts_add_up() {
    let r = run(&config(ProtocolKind::Periodic));
    let s = &r.report.metrics;
    assert_eq!(r.rows.len(), 50, "5 s = 50 ticks");
    assert_eq!(r.report.sim_seconds, 5.0);
    assert_eq!(r.report.traffic, "test-road");
    // Car 3 leaves after tick 20: 12 connected for 20 ticks, 11 for 30 → 570 vehicle-ticks.
    assert_eq!(r.rows[19].connected, 12);
    assert_eq!(r.rows[20].connected, 11);
    assert_eq!(s.vehicle_seconds, 57.0);
    // The periodic baseline sends at most one CPM per vehicle and tick, each carrying objects.
    let cpms: usize = r.rows.iter().map(|row| row.cpms).sum();
    assert_eq!(cpms as u64, s.cpms_sent);
    assert!(cpms > 0 && cpms <= 570, "{cpms}");
    assert!(s.objects_sent >= s.cpms_sent);
    // Every CPM is 121 B + 35 B per object (+ 35 B sensor information once a second).
    let bytes: u64 = r.rows.iter().map(|row| row.cpm_bytes).sum();
    let objects: u64 = r.rows.iter().map(|row| row.objects).sum();
    let headers = bytes - 35 * objects - 121 * cpms as u64;
    assert_eq!(
        headers % 35,
        0,
        "only whole sensor-information containers remain"
    );
    // Cooperation can only add to what the own cameras see.
    assert!(s.detection_ratio.unwrap() >= s.detection_ratio_local.unwrap());
    assert!(s.packet_reception_ratio.unwrap() > 0.0);
}

#[test]
fn obu_message_sizes_set_what_every_cpm_costs() {
    let paper = run(&config(ProtocolKind::Periodic));
    let mut c = config(ProtocolKind::Periodic);
    c.obu.cpm_header_bytes = 221;
    c.obu.cpm_object_bytes = 70;
    c.obu.cpm_sensor_info_bytes = 0;
    let resized = run(&c);
    // The periodic baseline sends the same CPMs whatever their size costs on air; only the
    // channel, and so what is delivered, differs.
    let (a, b) = (&paper.report.metrics, &resized.report.metrics);
    assert_eq!((a.cpms_sent, a.objects_sent), (b.cpms_sent, b.objects_sent));
    for (p, r) in paper.rows.iter().zip(&resized.rows) {
        // 221 B per CPM and 70 B per object, no sensor container.
        assert_eq!(
            r.cpm_bytes,
            221 * p.cpms as u64 + 70 * p.objects,
            "tick {}",
            r.tick
        );
    }
    assert!(b.channel_load.unwrap() > a.channel_load.unwrap());
    // ψ thresholds cut at 1 % of γ·τ (750 B a tick): ten or eleven neighbours' BSMs (300 B
    // each) put every vehicle at level 5 from tick 1 on; at tick 0 nothing was received yet, so
    // its 12 vehicle-ticks of 570 are at level 1.
    let mut low = config(ProtocolKind::Periodic);
    low.obu.psi_thresholds = [0.001, 0.002, 0.005, 0.01];
    let low = run(&low).report.metrics;
    assert_eq!(low.psi_distribution, [0.021053, 0.0, 0.0, 0.0, 0.978947]);
    assert_ne!(a.psi_distribution, low.psi_distribution);
}

#[test]
fn etsi_shares_fewer_object_records_than_periodic() {
    let periodic = run(&config(ProtocolKind::Periodic)).report.metrics;
    let etsi = run(&config(ProtocolKind::Etsi)).report.metrics;
    let lookahead = run(&config(ProtocolKind::EtsiLookahead)).report.metrics;
    let p = periodic.objects_per_vehicle_per_s.unwrap();
    let e = etsi.objects_per_vehicle_per_s.unwrap();
    assert!(e < p, "etsi {e} vs periodic {p}");
    // Look-ahead packs objects into fewer CPMs than plain ETSI.
    assert!(lookahead.cpms_per_vehicle_per_s.unwrap() <= etsi.cpms_per_vehicle_per_s.unwrap());
}

#[test]
fn drl_runs_the_firmware_on_a_random_blob() {
    let dir = tempfile::tempdir().unwrap();
    let blob = civs_model::random_blob(3, 16, false).unwrap();
    let path = dir.path().join("random.blob");
    std::fs::write(&path, blob).unwrap();
    let c = RunConfig {
        model: Some(path),
        ..config(ProtocolKind::Drl)
    };
    let a = without_wall_time(run(&c));
    assert_eq!(a.report.protocol, "drl");
    let cpms = a.report.metrics.cpms_per_vehicle_per_s.unwrap();
    assert!((0.0..=10.0).contains(&cpms), "{cpms}");
    assert_eq!(a.report, without_wall_time(run(&c)).report, "deterministic");
}

#[test]
fn drl_with_a_corrupt_blob_fails_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.blob");
    std::fs::write(&path, b"not a model").unwrap();
    let c = RunConfig {
        model: Some(path),
        ..config(ProtocolKind::Drl)
    };
    let map = open_map();
    let err = run_in_world(
        &c,
        &map,
        Box::new(RoadTraffic::new(2, 0, 0)),
        &mut |_, _| {},
    )
    .expect_err("a corrupt blob is refused");
    assert!(err.to_string().contains("bad.blob"), "{err}");
}

#[test]
fn outputs_are_written_and_the_config_reruns() {
    let mut c = config(ProtocolKind::Etsi);
    // As `civs simulate` resolves it: `[traffic_model] connected` is `vehicles` (and is not
    // written into config.toml).
    c.traffic_model.connected = c.vehicles;
    let r = run(&c);
    let dir = tempfile::tempdir().unwrap();
    write_outputs(dir.path(), &c, &r.rows, &r.report).unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("metrics.json")).unwrap())
            .unwrap();
    for key in [
        "detection_ratio",
        "packet_reception_ratio",
        "objects_per_vehicle_per_s",
        "wall_seconds",
        "aoi",
    ] {
        assert!(json.get(key).is_some(), "metrics.json lacks {key}");
    }
    let csv = std::fs::read_to_string(dir.path().join("ticks.csv")).unwrap();
    assert_eq!(csv.lines().count(), 51, "a header and 50 ticks");
    assert!(csv.starts_with("tick,time_s,agents,connected,cpms,"));
    let again = RunConfig::from_file(&dir.path().join("config.toml")).unwrap();
    assert_eq!(again, c);
    let temporary: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .filter(|n| n.to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(temporary.is_empty(), "temporary files left: {temporary:?}");
}

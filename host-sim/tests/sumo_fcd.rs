//! FCD replay on hand-written traces: numbers checkable by hand, and errors that name the line.

use civs_sim::sumo::{FcdOptions, FcdTraffic};
use civs_sim::world::{AgentKind, TrafficError, TrafficSource};

fn trace(text: &str) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fcd.xml");
    std::fs::write(&path, text).unwrap();
    (dir, path)
}

const GOOD: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<fcd-export>
    <timestep time="0.00">
        <vehicle id="car" x="10.00" y="-1.60" angle="90.00" type="DEFAULT_VEHTYPE" speed="10.00" pos="4.64" lane="A0B0_0" slope="0.00"/>
    </timestep>
    <timestep time="0.10">
        <vehicle id="car" x="11.00" y="-1.60" angle="90.00" type="DEFAULT_VEHTYPE" speed="10.50" pos="5.64" lane="A0B0_0" slope="0.00"/>
        <vehicle id="bus7" x="50.00" y="20.00" angle="0.00" type="city_bus" speed="5.00" acceleration="-1.25"/>
        <person id="p" x="3.00" y="4.00" angle="180.00" type="DEFAULT_PEDTYPE" speed="1.20" edge="e"/>
    </timestep>
    <timestep time="0.20"/>
</fcd-export>
"#;

#[test]
fn a_trace_replays_one_timestep_per_tick_with_converted_poses() {
    let (_dir, path) = trace(GOOD);
    let mut fcd = FcdTraffic::open(&path, &FcdOptions::default()).unwrap();
    let first = fcd.step(0.1).unwrap().to_vec();
    assert_eq!(first.len(), 1);
    // DEFAULT_VEHTYPE is 5 m × 1.8 m: front bumper at x = 10 heading east → centre x = 7.5.
    let car = first[0];
    assert_eq!((car.id, car.kind), (0, AgentKind::ConnectedCar));
    assert_eq!((car.pose.x, car.pose.y, car.pose.heading), (7.5, -1.6, 0.0));
    assert_eq!((car.length, car.width, car.acceleration), (5.0, 1.8, 0.0));

    let second = fcd.step(0.1).unwrap().to_vec();
    assert_eq!(second.len(), 3);
    // Ids: car keeps 0; new this tick: vehicles before persons, by SUMO id.
    let car = second[0];
    assert_eq!(car.id, 0);
    // 10 → 10.5 m/s in 0.1 s: 5 m/s² (no acceleration attribute).
    assert!((car.acceleration - 5.0).abs() < 1e-4);
    // "city_bus" is unknown: a bus by its name, SUMO's bus size 12 m × 2.5 m; heading north,
    // centre 6 m south of the front; acceleration from the trace.
    let bus = second[1];
    assert_eq!(
        (bus.id, bus.kind, bus.length, bus.width),
        (1, AgentKind::Bus, 12.0, 2.5)
    );
    assert!((bus.pose.x - 50.0).abs() < 1e-5 && (bus.pose.y - 14.0).abs() < 1e-5);
    assert!((bus.pose.heading - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
    assert_eq!(bus.acceleration, -1.25);
    // The person walks south: heading −π/2, 0.215 m long.
    let p = second[2];
    assert_eq!((p.id, p.kind), (2, AgentKind::Pedestrian));
    assert!((p.pose.heading + std::f32::consts::FRAC_PI_2).abs() < 1e-6);
    assert!((p.pose.y - (4.0 + 0.1075)).abs() < 1e-5);

    // An empty timestep is a tick without road users; then the trace ends.
    assert!(fcd.step(0.1).unwrap().is_empty());
    match fcd.step(0.1) {
        Err(TrafficError::Ended { at_s, .. }) => assert!((at_s - 0.2).abs() < 1e-9),
        other => panic!("expected the end of the trace, got {other:?}"),
    }
}

#[test]
fn a_malformed_trace_names_the_line() {
    let bad = GOOD.replace(r#"x="11.00""#, r#"x="eleven""#);
    let (_dir, path) = trace(&bad);
    let mut fcd = FcdTraffic::open(&path, &FcdOptions::default()).unwrap();
    fcd.step(0.1).unwrap();
    let err = fcd.step(0.1).unwrap_err().to_string();
    assert!(
        err.contains("fcd.xml:7 ") && err.contains(r#"<vehicle x="eleven">: not a finite number"#),
        "{err}"
    );

    // Not well-formed XML (an unclosed attribute quote) is also reported with its line.
    let broken = GOOD.replace(r#"<timestep time="0.20"/>"#, r#"<timestep time="0.20/>"#);
    let (_dir, path) = trace(&broken);
    let mut fcd = FcdTraffic::open(&path, &FcdOptions::default()).unwrap();
    fcd.step(0.1).unwrap();
    fcd.step(0.1).unwrap();
    let err = fcd.step(0.1).unwrap_err().to_string();
    assert!(
        err.contains("fcd.xml:") && err.contains("not well-formed XML"),
        "{err}"
    );
}

#[test]
fn a_gap_between_timesteps_or_a_truncated_trace_is_an_error() {
    let gap = GOOD.replace(r#"time="0.10""#, r#"time="0.30""#);
    let (_dir, path) = trace(&gap);
    let mut fcd = FcdTraffic::open(&path, &FcdOptions::default()).unwrap();
    fcd.step(0.1).unwrap();
    let err = fcd.step(0.1).unwrap_err().to_string();
    assert!(
        err.contains("fcd.xml:6 ")
            && err.contains("timesteps at 0.00 s and 0.30 s are 0.30 s apart, expected 0.10 s"),
        "{err}"
    );

    let cut = &GOOD[..GOOD.find("<person").unwrap()];
    let (_dir, path) = trace(cut);
    let mut fcd = FcdTraffic::open(&path, &FcdOptions::default()).unwrap();
    fcd.step(0.1).unwrap();
    let err = fcd.step(0.1).unwrap_err().to_string();
    assert!(
        err.contains("ends inside the timestep at 0.10 s (truncated trace?)"),
        "{err}"
    );

    // A tick that differs from the trace's spacing is refused rather than resampled.
    let (_dir, path) = trace(GOOD);
    let mut fcd = FcdTraffic::open(&path, &FcdOptions::default()).unwrap();
    let err = fcd.step(0.05).unwrap_err().to_string();
    assert_eq!(
        err,
        "FCD steps 0.100 s, but the simulation asked for a 0.050 s tick"
    );
}

#[test]
fn a_gzipped_trace_replays_like_the_plain_one_and_a_corrupt_one_names_the_file() {
    use std::io::Write;
    let text = r#"<fcd-export>
    <timestep time="0.00">
        <vehicle id="a" x="10" y="20" angle="90" type="DEFAULT_VEHTYPE" speed="3"/>
    </timestep>
    <timestep time="0.10">
        <vehicle id="a" x="10.3" y="20" angle="90" type="DEFAULT_VEHTYPE" speed="3"/>
    </timestep>
</fcd-export>
"#;
    let (dir, plain) = trace(text);
    // Named like SUMO names its compressed outputs; recognised by the gzip magic, not the name.
    let gz = dir.path().join("fcd.xml.gz");
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    enc.write_all(text.as_bytes()).unwrap();
    std::fs::write(&gz, enc.finish().unwrap()).unwrap();
    let mut a = FcdTraffic::open(&plain, &FcdOptions::default()).unwrap();
    let mut b = FcdTraffic::open(&gz, &FcdOptions::default()).unwrap();
    for _ in 0..2 {
        assert_eq!(a.step(0.1).unwrap(), b.step(0.1).unwrap());
    }
    assert!(b.step(0.1).is_err(), "the trace has two timesteps");

    // The gzip magic, then garbage.
    let bad = dir.path().join("bad.xml.gz");
    std::fs::write(&bad, [0x1f, 0x8b, 0x08, 0x00, 1, 2, 3, 4, 5, 6, 7, 8, 9]).unwrap();
    let mut fcd = FcdTraffic::open(&bad, &FcdOptions::default()).unwrap();
    let err = fcd.step(0.1).unwrap_err().to_string();
    assert!(
        err.starts_with(&format!("cannot read {}: ", bad.display())),
        "{err}"
    );
}

#[test]
fn vehicle_types_of_the_route_files_give_classes_and_sizes() {
    let dir = tempfile::tempdir().unwrap();
    let routes = dir.path().join("my.rou.xml");
    std::fs::write(
        &routes,
        r#"<routes>
    <vType id="coach" vClass="bus"/>
    <vType id="van" vClass="delivery" length="5.5"/>
</routes>
"#,
    )
    .unwrap();
    let trace = dir.path().join("fcd.xml");
    std::fs::write(
        &trace,
        r#"<fcd-export>
    <timestep time="5.00">
        <vehicle id="a" x="0" y="0" angle="90" type="coach" speed="0"/>
        <vehicle id="b" x="0" y="0" angle="90" type="van" speed="0"/>
    </timestep>
</fcd-export>
"#,
    )
    .unwrap();
    let opts = FcdOptions::with_route_files(&[&routes]).unwrap();
    let mut fcd = FcdTraffic::open(&trace, &opts).unwrap();
    let agents = fcd.step(0.1).unwrap();
    // vClass bus without a length: SUMO's bus default 12 m × 2.5 m.
    assert_eq!(
        (agents[0].kind, agents[0].length, agents[0].width),
        (AgentKind::Bus, 12.0, 2.5)
    );
    // delivery is a truck for us; its own length, SUMO's delivery width 2.16 m.
    assert_eq!(
        (agents[1].kind, agents[1].length, agents[1].width),
        (AgentKind::Truck, 5.5, 2.16)
    );
    assert_eq!(fcd.time_s(), Some(5.0));
}

//! The ETSI protocols inside the simulation loop, on the hand-built road of tests/common (12
//! connected vehicles, 5 s, the default camera noise): the tracker's estimates re-trigger the
//! rules less than the raw detections, and DCC never sends more CPMs than plain ETSI.

mod common;

use civs_sim::config::RunConfig;
use civs_sim::metrics::MetricsSummary;
use civs_sim::protocols::etsi::EtsiConfig;
use civs_sim::protocols::ProtocolKind;
use civs_sim::sim::run_in_world;

use common::{open_map, RoadTraffic};

fn metrics(protocol: ProtocolKind, etsi: EtsiConfig) -> MetricsSummary {
    let config = RunConfig {
        vehicles: 12,
        duration: 5.0,
        protocol,
        seed: 7,
        etsi,
        ..RunConfig::default()
    };
    let map = open_map();
    run_in_world(
        &config,
        &map,
        Box::new(RoadTraffic::new(12, 3, 20)),
        &mut |_, _| {},
    )
    .unwrap()
    .report
    .metrics
}

#[test]
fn rules_on_tracks_send_fewer_objects_than_rules_on_raw_detections() {
    let raw = EtsiConfig::before_issue_12();
    for kind in [ProtocolKind::Etsi, ProtocolKind::EtsiLookahead] {
        let tracks = metrics(kind, EtsiConfig::default());
        let detections = metrics(kind, raw);
        let (t, d) = (
            tracks.objects_per_vehicle_per_s.unwrap(),
            detections.objects_per_vehicle_per_s.unwrap(),
        );
        assert!(
            t < d,
            "{kind:?}: {t} objects/vehicle/s on tracks vs {d} on detections"
        );
    }
}

#[test]
fn dcc_never_sends_more_cpms_than_plain_etsi() {
    let etsi = metrics(ProtocolKind::Etsi, EtsiConfig::default());
    let dcc = metrics(ProtocolKind::EtsiDcc, EtsiConfig::default());
    let (e, d) = (
        etsi.cpms_per_vehicle_per_s.unwrap(),
        dcc.cpms_per_vehicle_per_s.unwrap(),
    );
    assert!(d <= e, "etsi-dcc {d} CPMs/vehicle/s vs etsi {e}");
    assert!(d > 0.0);
}

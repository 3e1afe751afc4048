//! Short host-in-the-loop runs shared by the tests.
#![allow(dead_code)]

use std::path::PathBuf;
use std::time::Duration;

use civs_hil::FaultSpec;
use civs_sim::config::RunConfig;
use civs_sim::hil::{HilOptions, HilReport, Transport};

/// The OBU program cargo built for these tests.
pub fn obu_binary() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_civs-obu"))
}

/// town02, `vehicles` connected vehicles, `ticks` ticks, seed 3, random weights.
pub fn options(obus: usize, vehicles: usize, ticks: u32, faults: &str) -> HilOptions {
    let mut config = RunConfig {
        map: "town02".into(),
        vehicles,
        duration: f64::from(ticks) / 10.0,
        seed: 3,
        model: None,
        ..RunConfig::default()
    };
    config.traffic_model.connected = vehicles;
    HilOptions {
        config,
        obus,
        connect: Vec::new(),
        transport: Transport::Udp,
        can_iface: "mem".into(),
        can_fd: false,
        faults: FaultSpec::parse(faults).unwrap(),
        timeout: Duration::from_millis(2000),
        obu_binary: obu_binary(),
        float_check: false,
    }
}

/// Every OBU decision was compared with the in-process firmware, and none differed.
pub fn assert_all_checked_and_equal(report: &HilReport) {
    for o in &report.obus {
        let counters = o.counters.expect("the OBU answered GetCounters at the end");
        assert_eq!(o.mismatches, 0, "{}", report.describe());
        assert_eq!(
            o.decisions_checked,
            u64::from(counters.decisions),
            "every decision the OBU took was checked: {}",
            report.describe()
        );
    }
}

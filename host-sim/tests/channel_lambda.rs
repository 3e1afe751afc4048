//! Which transmitters Eq. 1's λ counts (`channel.lambda`), on a scene computed by hand.

use civs_sim::channel::{Channel, ChannelConfig, LambdaCount, MessageKind, Station, Transmission};

/// A receiver at the origin; three senders 100, 200 and 400 m east, all within the 500 m
/// interference distance. Every sender sends a 2400-bit BSM; only the first also sends an
/// 800-bit CPM.
fn scene() -> (Vec<Transmission>, Vec<Station>) {
    let senders = [(1u32, 100.0f32), (2, 200.0), (3, 400.0)];
    let mut tx = Vec::new();
    for &(id, x) in &senders {
        tx.push(Transmission {
            sender: id,
            position: (x, 0.0),
            kind: MessageKind::Bsm,
            bits: 2400,
        });
    }
    tx.push(Transmission {
        sender: 1,
        position: (100.0, 0.0),
        kind: MessageKind::Cpm,
        bits: 800,
    });
    let mut stations = vec![Station {
        id: 0,
        position: (0.0, 0.0),
    }];
    stations.extend(senders.iter().map(|&(id, x)| Station {
        id,
        position: (x, 0.0),
    }));
    (tx, stations)
}

fn load_at_origin(lambda: LambdaCount) -> (u32, f64, f64) {
    let cfg = ChannelConfig {
        lambda,
        ..ChannelConfig::default()
    };
    let (tx, stations) = scene();
    let out = Channel::new(cfg, 1).unwrap().tick(0, &tx, &stations);
    let r = out.loads.iter().find(|l| l.receiver == 0).unwrap();
    (r.transmitters, r.load, r.reception_probability)
}

#[test]
fn cpm_senders_count_only_the_stations_that_send_a_cpm() {
    // λ = 1 (station 1), s = 800 bit (the mean CPM size): λ·s/(γ·τ) = 800 / 600 000.
    let (lambda, load, p) = load_at_origin(LambdaCount::CpmSenders);
    assert_eq!(lambda, 1);
    assert!((load - 800.0 / 600_000.0).abs() < 1e-12, "{load}");
    assert!((p - (-800.0f64 / 600_000.0).exp()).abs() < 1e-12, "{p}");
}

#[test]
fn all_senders_count_every_station_that_sends_anything() {
    // λ = 3, s = 800 bit: 2400 / 600 000.
    let (lambda, load, _) = load_at_origin(LambdaCount::AllSenders);
    assert_eq!(lambda, 3);
    assert!((load - 2400.0 / 600_000.0).abs() < 1e-12, "{load}");
}

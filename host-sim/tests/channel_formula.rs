//! The channel against hand computation: Eq. 1, the size term s, range and interference cuts.

use civs_sim::channel::{
    mean_message_bits, reception_probability, Channel, ChannelConfig, Delivery, MessageKind,
    Station, Transmission,
};

fn tx(sender: u32, x: f32, y: f32, kind: MessageKind, bits: u32) -> Transmission {
    Transmission {
        sender,
        position: (x, y),
        kind,
        bits,
    }
}

fn st(id: u32, x: f32, y: f32) -> Station {
    Station {
        id,
        position: (x, y),
    }
}

fn channel() -> Channel {
    Channel::new(ChannelConfig::default(), 1).unwrap()
}

#[test]
fn three_transmitters_of_800_bit_cpms_give_exp_of_minus_0_004() {
    // Receiver 0 at the origin; transmitters at 100 m, 200 m and 400 m (all within 500 m).
    // λ = 3, s = 800, γτ = 6e6 · 0.1 = 600 000: p = exp(−3·800/600000) = exp(−0.004) = 0.996008.
    let stations = [
        st(0, 0.0, 0.0),
        st(1, 100.0, 0.0),
        st(2, 0.0, 200.0),
        st(3, -400.0, 0.0),
    ];
    let txs: Vec<_> = (1..=3)
        .map(|i| {
            tx(
                i,
                stations[i as usize].position.0,
                stations[i as usize].position.1,
                MessageKind::Cpm,
                800,
            )
        })
        .collect();
    let out = channel().tick(0, &txs, &stations);
    assert_eq!(out.mean_message_bits, 800.0);
    let r0 = out.loads[0];
    assert_eq!((r0.receiver, r0.transmitters), (0, 3));
    assert!((r0.load - 0.004).abs() < 1e-12);
    assert!((r0.reception_probability - 0.996_008).abs() < 1e-6);
    assert!(
        (reception_probability(3, 800.0, &ChannelConfig::default()) - (-0.004f64).exp()).abs()
            < 1e-15
    );
    // Station 1 hears 2 and 3 (distances 223.6 m and 500 m): λ = 2; it does not count itself.
    assert_eq!(out.loads[1].transmitters, 2);
    // Mean load over the 4 stations: λ = 3, 2, 2 (station 2 to 3: 447.2 m), 2 (3 to 2: 447.2 m).
    assert!((out.mean_load - (3.0 + 2.0 + 2.0 + 2.0) / 4.0 * 800.0 / 600_000.0).abs() < 1e-12);
}

#[test]
fn s_is_the_mean_cpm_size_or_the_mean_bsm_size_without_cpms() {
    let cpms = [
        tx(1, 0.0, 0.0, MessageKind::Cpm, 800),
        tx(2, 0.0, 0.0, MessageKind::Cpm, 1000),
    ];
    let bsm = tx(3, 0.0, 0.0, MessageKind::Bsm, 2400);
    // BSMs do not enter s when CPMs are sent: (800 + 1000) / 2.
    assert_eq!(mean_message_bits(&[cpms[0], bsm, cpms[1]]), 900.0);
    assert_eq!(
        mean_message_bits(&[bsm, tx(4, 0.0, 0.0, MessageKind::Bsm, 2000)]),
        2200.0
    );
    assert_eq!(mean_message_bits(&[]), 0.0);
}

#[test]
fn a_sender_with_a_bsm_and_a_cpm_counts_once_in_lambda() {
    let stations = [st(0, 0.0, 0.0), st(5, 10.0, 0.0)];
    let txs = [
        tx(5, 10.0, 0.0, MessageKind::Bsm, 2400),
        tx(5, 10.0, 0.0, MessageKind::Cpm, 1200),
    ];
    let out = channel().tick(0, &txs, &stations);
    assert_eq!(out.loads[0].transmitters, 1);
    assert!((out.loads[0].load - 1200.0 / 600_000.0).abs() < 1e-12);
    // Both messages reach station 0, never the sender itself.
    let receivers: Vec<(usize, u32)> = out
        .with_tx_index()
        .map(|(tx_index, d)| (tx_index, stations[d.station().get()].id))
        .collect();
    assert_eq!(receivers, vec![(0, 0), (1, 0)]);
    assert_eq!(
        (out.of(0).len(), out.of(1).len(), out.of(2).len()),
        (1, 1, 0)
    );
    assert_eq!(out.loads[1].transmitters, 0);
    // Station 0 received the bits of what was delivered to it (p = exp(-0.002) ≈ 0.998 each), the
    // sender nothing.
    let delivered: u64 = out
        .with_tx_index()
        .filter(|(_, d)| d.delivered())
        .map(|(tx_index, _)| u64::from(txs[tx_index].bits))
        .sum();
    assert_eq!(out.received_bits, vec![delivered, 0]);
    assert!([0, 1200, 2400, 3600].contains(&delivered));
}

#[test]
fn range_is_cut_at_300_m_inclusive() {
    let stations = [
        st(0, 0.0, 0.0),
        st(1, 300.0, 0.0),
        st(2, 300.01, 0.0),
        st(3, 0.0, -299.99),
        st(4, 212.2, 212.2),
    ];
    let out = channel().tick(0, &[tx(0, 0.0, 0.0, MessageKind::Cpm, 1000)], &stations);
    let got: Vec<(u32, f32)> = out
        .deliveries
        .iter()
        .map(|d: &Delivery| (stations[d.station().get()].id, d.distance_m))
        .collect();
    // (212.2, 212.2) is 300.096 m away: out.
    assert_eq!(got.len(), 2, "{got:?}");
    assert_eq!(got[0].0, 1);
    assert_eq!(got[0].1, 300.0);
    assert_eq!(got[1].0, 3);
    assert!((got[1].1 - 299.99).abs() < 1e-3);
}

#[test]
fn interference_is_counted_out_to_500_m_inclusive() {
    // Receiver at the origin; transmitters at exactly 500 m (counts) and 500.01 m (does not).
    let stations = [
        st(0, 0.0, 0.0),
        st(1, 500.0, 0.0),
        st(2, 0.0, 500.01),
        st(3, -300.0, -400.0),
    ];
    // CPM senders, so that they count in λ whichever `channel.lambda` is chosen.
    let txs = [
        tx(1, 500.0, 0.0, MessageKind::Cpm, 2400),
        tx(2, 0.0, 500.01, MessageKind::Cpm, 2400),
        tx(3, -300.0, -400.0, MessageKind::Cpm, 2400),
    ];
    let out = channel().tick(0, &txs, &stations);
    // 1 at 500 m and 3 at sqrt(300² + 400²) = 500 m count, 2 at 500.01 m does not: λ = 2.
    assert_eq!(out.loads[0].transmitters, 2);
    // But none of them is within 300 m of the receiver: no delivery to it at all.
    assert!(out
        .deliveries
        .iter()
        .all(|d| stations[d.station().get()].id != 0));
}

#[test]
fn bad_parameters_are_refused_with_their_key() {
    let cfg = ChannelConfig {
        gamma_bps: 0.0,
        ..ChannelConfig::default()
    };
    let err = Channel::new(cfg, 1).unwrap_err();
    assert_eq!(
        err.to_string(),
        "channel.gamma_bps = 0 is invalid: allowed finite and > 0"
    );
    let bad = toml::from_str::<ChannelConfig>("range = 100")
        .unwrap_err()
        .to_string();
    assert!(bad.contains("unknown field `range`"), "{bad}");
    let ok: ChannelConfig = toml::from_str("range_m = 150").unwrap();
    assert_eq!(
        ok,
        ChannelConfig {
            range_m: 150.0,
            ..ChannelConfig::default()
        }
    );
}

#[test]
fn receivers_and_distances_are_the_same_when_every_station_is_in_range() {
    // Five stations within 150 m of each other: every one is in range of every sender, which
    // the channel handles without a range test. A sixth station 10 km away takes that shortcut
    // away; the records of the first five must not change (nor their outcomes: the draws are a
    // function of sender, receiver and tick).
    let near = [
        st(10, 0.0, 0.0),
        st(11, 37.5, 12.25),
        st(12, -80.125, 40.0),
        st(13, 20.0, -99.9),
        st(14, -60.0, -60.0),
    ];
    let txs: Vec<Transmission> = near
        .iter()
        .map(|s| tx(s.id, s.position.0, s.position.1, MessageKind::Cpm, 1600))
        .collect();
    let records = |stations: &[Station]| -> Vec<(usize, u32, f32, bool)> {
        let out = channel().tick(3, &txs, stations);
        out.with_tx_index()
            .map(|(k, d)| {
                let receiver = stations[d.station().get()].id;
                (k, receiver, d.distance_m, d.delivered())
            })
            .filter(|&(_, receiver, _, _)| receiver != 99)
            .collect()
    };
    let small = records(&near);
    let mut with_far = near.to_vec();
    with_far.push(st(99, 10_000.0, 0.0));
    assert_eq!(small, records(&with_far));
    // Each sender reaches the four others; station 11 is √(37.5² + 12.25²) = √1556.3125 = 39.450127 m from station 10.
    assert_eq!(small.len(), 5 * 4);
    assert_eq!((small[0].1, small[0].2), (11, 39.450_127));
}

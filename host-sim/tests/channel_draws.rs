//! Reception draws: empirical rates within binomial tolerance, and determinism regardless of the
//! order transmissions and receivers are given in.

use civs_sim::channel::{Channel, ChannelConfig, MessageKind, Station, Transmission};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Ten senders on a 10 m line, CPMs of 41 588 bits, and one silent receiver: λ = 10,
/// load = 10 · 41588 / 600000 = 0.693133, p = exp(−0.693133) = 0.500007.
fn half_probability_scene() -> (Vec<Transmission>, Vec<Station>) {
    let txs = (1..=10)
        .map(|i| Transmission {
            sender: i,
            position: (i as f32 * 10.0, 0.0),
            kind: MessageKind::Cpm,
            bits: 41_588,
        })
        .collect();
    let mut stations: Vec<Station> = (1..=10)
        .map(|i| Station {
            id: i,
            position: (i as f32 * 10.0, 0.0),
        })
        .collect();
    stations.push(Station {
        id: 0,
        position: (0.0, 5.0),
    });
    (txs, stations)
}

#[test]
fn empirical_reception_matches_p_within_binomial_tolerance() {
    let (txs, stations) = half_probability_scene();
    let channel = Channel::new(ChannelConfig::default(), 42).unwrap();
    let (mut trials, mut received) = (0u32, 0u32);
    for tick in 0..2000 {
        let out = channel.tick(tick, &txs, &stations);
        let at_receiver = out.loads.iter().find(|l| l.receiver == 0).unwrap();
        assert!(
            (at_receiver.reception_probability - 0.500_007).abs() < 1e-6,
            "{at_receiver:?}"
        );
        for d in out
            .deliveries
            .iter()
            .filter(|d| stations[d.station().get()].id == 0)
        {
            trials += 1;
            received += d.delivered() as u32;
        }
    }
    // 20 000 Bernoulli(0.5): mean 10 000, σ = 70.7; 5 σ = 354.
    assert_eq!(trials, 20_000);
    assert!(
        (received as i64 - 10_000).abs() < 354,
        "{received} of {trials}"
    );
}

#[test]
fn light_load_delivers_almost_everything_heavy_load_almost_nothing() {
    let channel = Channel::new(ChannelConfig::default(), 5).unwrap();
    let stations = [
        Station {
            id: 0,
            position: (0.0, 0.0),
        },
        Station {
            id: 1,
            position: (50.0, 0.0),
        },
    ];
    // A CPM sender, so that it counts in λ whichever `channel.lambda` is chosen.
    let light = [Transmission {
        sender: 1,
        position: (50.0, 0.0),
        kind: MessageKind::Cpm,
        bits: 2400,
    }];
    // p = exp(−2400/600000) = 0.996: over 1000 ticks expect 996 ± 2 (σ); allow 5 σ = 10.
    let got: u32 = (0..1000)
        .map(|t| channel.tick(t, &light, &stations).deliveries[0].delivered() as u32)
        .sum();
    assert!((986..=1000).contains(&got), "{got}");
    // One sender of 6 Mbit in one tick: p = exp(−10) = 4.5e-5: expect 0 in 1000 (P(any) = 4.4 %).
    let heavy = [Transmission {
        bits: 6_000_000,
        ..light[0]
    }];
    let got: u32 = (0..1000)
        .map(|t| channel.tick(t, &heavy, &stations).deliveries[0].delivered() as u32)
        .sum();
    assert!(got <= 2, "{got}");
}

type Outcome = Vec<(u32, u32, MessageKind, bool, u32)>;

fn outcomes(channel: &Channel, tick: u32, txs: &[Transmission], stations: &[Station]) -> Outcome {
    let out = channel.tick(tick, txs, stations);
    let mut v: Outcome = out
        .with_tx_index()
        .map(|(tx_index, d)| {
            let t = txs[tx_index];
            (
                t.sender,
                stations[d.station().get()].id,
                t.kind,
                d.delivered(),
                d.distance_m.to_bits(),
            )
        })
        .collect();
    v.sort_by_key(|o| (o.0, o.1, o.2 == MessageKind::Cpm));
    v
}

fn random_scene(rng: &mut ChaCha8Rng) -> (Vec<Transmission>, Vec<Station>) {
    use rand::Rng;
    let stations: Vec<Station> = (0..150)
        .map(|id| Station {
            id,
            position: (rng.gen_range(0.0..900.0), rng.gen_range(0.0..400.0)),
        })
        .collect();
    let mut txs = Vec::new();
    for s in &stations {
        txs.push(Transmission {
            sender: s.id,
            position: s.position,
            kind: MessageKind::Bsm,
            bits: 2400,
        });
        if rng.gen_bool(0.6) {
            let bits = 8 * (121 + 35 * rng.gen_range(0..20));
            txs.push(Transmission {
                sender: s.id,
                position: s.position,
                kind: MessageKind::Cpm,
                bits,
            });
        }
    }
    (txs, stations)
}

#[test]
fn same_seed_same_outcomes_in_any_order_and_other_seeds_differ() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (txs, stations) = random_scene(&mut rng);
    let channel = Channel::new(ChannelConfig::default(), 77).unwrap();
    let reference = outcomes(&channel, 12, &txs, &stations);
    assert!(reference.len() > 5_000, "{} receptions", reference.len());
    assert!(
        reference.iter().any(|o| !o.3),
        "some losses expected at this load"
    );
    // Again: identical, including the order of the deliveries.
    assert_eq!(
        channel.tick(12, &txs, &stations),
        channel.tick(12, &txs, &stations)
    );
    // Shuffled transmissions and receivers: the same set of outcomes.
    for _ in 0..3 {
        let (mut t2, mut s2) = (txs.clone(), stations.clone());
        t2.shuffle(&mut rng);
        s2.shuffle(&mut rng);
        assert_eq!(outcomes(&channel, 12, &t2, &s2), reference);
    }
    // Another seed or another tick: different draws.
    let other = Channel::new(ChannelConfig::default(), 78).unwrap();
    assert_ne!(outcomes(&other, 12, &txs, &stations), reference);
    assert_ne!(outcomes(&channel, 13, &txs, &stations), reference);
}

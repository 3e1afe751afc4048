//! The firmware's per-tick decision, end to end: a blob from `civs-model`, scenes handed in
//! directly and through the wire (frames → inbox → decision), checked against the stages called
//! one by one. The blob is built from seeded RANDOM weights: these tests check plumbing and
//! invariants, never decision quality.

use civs_firmware::config::ObuConfig;
use civs_firmware::messages::{Bsm, Cpm, Cpms, ObjectClass, ObjectList, PerceivedObject, Pose};
use civs_firmware::obu::{Inbox, InboxEvent};
use civs_firmware::policy::{
    assemble_cpm, decide, Action, Decision, SharedDecision, TickInputs, TickOutcome,
};
use civs_firmware::window::Continuity;
use civs_firmware::wire::{self, WireMessage};

fn blob(with_float: bool) -> Vec<u8> {
    civs_model::random_blob(7, 32, with_float).expect("random blob")
}

fn car(id: u16, ahead: f32, left: f32) -> PerceivedObject {
    PerceivedObject {
        id,
        class: ObjectClass::Car,
        ahead,
        left,
        heading: 0.0,
        speed: 8.0,
        length: 4.54,
        width: 1.76,
        confidence: 90,
    }
}

fn bsm(station: u32, tick: u32, x: f32, y: f32) -> Bsm {
    Bsm {
        station,
        tick,
        pose: Pose { x, y, heading: 0.0 },
        speed: 10.0,
        acceleration: 0.0,
    }
}

/// A scripted scene: the ego drives east at 10 m/s; the number of neighbours grows with the tick
/// so the load and the projection change from tick to tick.
struct Scene {
    ego: Bsm,
    detections: Vec<PerceivedObject>,
    bsms: Vec<Bsm>,
    cpms: Vec<Cpm>,
}

fn scene(tick: u32) -> Scene {
    let x0 = tick as f32;
    let ego = bsm(1, tick, x0, 0.0);
    let detections = (0..(tick % 5 + 1) as u16)
        .map(|k| {
            car(
                k,
                8.0 + 12.0 * k as f32,
                if k % 2 == 0 { 2.0 } else { -3.0 },
            )
        })
        .collect();
    let bsms: Vec<Bsm> = (0..tick * 12)
        .map(|k| bsm(100 + k, tick, x0 + 5.0 + k as f32, 3.5))
        .collect();
    let mut objects = ObjectList::new();
    objects.push(car(0, 20.0, 0.0)).expect("capacity");
    let cpms = vec![Cpm {
        station: 100,
        tick,
        pose: Pose {
            x: x0 + 5.0,
            y: 3.5,
            heading: 0.0,
        },
        speed: 10.0,
        sensor_info: false,
        objects,
    }];
    Scene {
        ego,
        detections,
        bsms,
        cpms,
    }
}

fn inputs(s: &Scene, tick: u32) -> TickInputs<'_> {
    TickInputs {
        tick,
        ego: s.ego,
        detections: &s.detections,
        bsms: &s.bsms,
        cpms: Cpms::Slice(&s.cpms),
    }
}

/// The simulator's drl vehicles run `SharedDecision` on one `PackedPlan` (its forward pass read
/// from the window's rows, not the tensor): the same outcomes as a `Decision` on the same blob,
/// tick for tick, across a gap and a reset.
#[test]
fn a_shared_decision_on_a_packed_plan_decides_as_a_decision() {
    let blob = blob(false);
    let mut own = Decision::from_blob(ObuConfig::PAPER, &blob).expect("valid blob");
    let packed = Box::new(civs_firmware::qnet::PackedPlan::new(
        civs_firmware::qnet::Plan::from_blob(&blob).expect("valid blob"),
    ));
    let mut shared = SharedDecision::new(ObuConfig::PAPER);
    for tick in [0u32, 1, 2, 3, 6, 7, 8, 9, 10, 11, 12, 13, 2, 3, 4] {
        let s = scene(tick);
        let i = inputs(&s, tick);
        let expected = own.tick(&i);
        let outcome = shared.tick(&i, &packed);
        assert_eq!(outcome, expected, "tick {tick}");
    }
    assert_eq!(shared.window(), own.window());
}

#[test]
fn tick_is_the_composition_of_the_stages() {
    let blob = blob(true);
    let mut whole = Decision::from_blob(ObuConfig::PAPER, &blob).expect("valid blob");
    let mut staged = Decision::from_blob(ObuConfig::PAPER, &blob).expect("valid blob");
    whole.set_float_check(true);
    staged.set_float_check(true);
    // Contiguous ticks, a gap of two, a step back (reset), then contiguous again.
    use Continuity::{Contiguous, Reset, Skipped};
    let script = [
        (0u32, Contiguous),
        (1, Contiguous),
        (2, Contiguous),
        (5, Skipped(2)),
        (6, Contiguous),
        (3, Reset),
        (4, Contiguous),
        (5, Contiguous),
    ];
    for (tick, expected_continuity) in script {
        let s = scene(tick);
        let i = inputs(&s, tick);
        let outcome = whole.tick(&i);

        let cells = staged.project(&i);
        let psi = staged.estimate_load(&i);
        let continuity = staged.push_window(tick, cells, psi);
        let q = staged.forward_i8();
        let q_f32 = staged.forward_f32();
        let action = decide(&q);
        assert_eq!(outcome.cells, cells, "tick {tick}");
        assert_eq!(outcome.psi, psi, "tick {tick}");
        assert_eq!(outcome.continuity, continuity, "tick {tick}");
        assert_eq!(outcome.q, q, "tick {tick}");
        assert_eq!(outcome.q_f32, q_f32, "tick {tick}");
        assert_eq!(outcome.action, action, "tick {tick}");
        assert_eq!(outcome.continuity, expected_continuity, "tick {tick}");
    }
}

#[test]
fn continuity_is_reported_through_tick() {
    let blob = blob(false);
    let mut d = Decision::from_blob(ObuConfig::PAPER, &blob).expect("valid blob");
    let mut run = |tick: u32| {
        let s = scene(tick);
        d.tick(&inputs(&s, tick)).continuity
    };
    assert_eq!(run(0), Continuity::Contiguous);
    assert_eq!(run(1), Continuity::Contiguous);
    assert_eq!(run(4), Continuity::Skipped(2)); // ticks 2 and 3 missing
    assert_eq!(run(4), Continuity::Reset); // a repeated tick does not follow the last one
    assert_eq!(run(5), Continuity::Contiguous);
}

#[test]
fn a_cpm_is_sent_exactly_when_transmitting_and_holds_the_local_objects() {
    // Random weights decide one way or the other per seed; over these seeds both actions occur,
    // which the last assertion checks so that both branches below are exercised.
    let mut seen = [0usize; 2];
    for seed in 1..=6 {
        let blob = civs_model::random_blob(seed, 32, false).expect("random blob");
        let mut d = Decision::from_blob(ObuConfig::PAPER, &blob).expect("valid blob");
        for tick in 0..30 {
            let s = scene(tick);
            let i = inputs(&s, tick);
            let outcome = d.tick(&i);
            seen[(outcome.action == Action::Discard) as usize] += 1;
            match outcome.action {
                Action::Transmit => {
                    let cpm = outcome.cpm.as_ref().expect("Transmit carries a CPM");
                    assert_eq!(cpm, &assemble_cpm(&i));
                    assert_eq!(cpm.station, 1);
                    assert_eq!(cpm.objects.len(), s.detections.len());
                    // Nearest first: ranges never decrease along the list.
                    let r: Vec<f32> = cpm.objects.iter().map(|o| o.ahead.hypot(o.left)).collect();
                    assert!(r.windows(2).all(|w| w[0] <= w[1]), "{r:?}");
                }
                Action::Discard => assert!(outcome.cpm.is_none(), "seed {seed} tick {tick}"),
            }
            // The decision is the argmax of the raw int32 Q-values, ties Discard.
            let [t, di] = outcome.q.raw;
            assert_eq!(outcome.action == Action::Transmit, t > di);
        }
    }
    assert!(
        seen[0] > 0 && seen[1] > 0,
        "transmit/discard counts {seen:?}"
    );
}

#[test]
fn the_float_check_runs_only_when_asked_and_possible() {
    let with = blob(true);
    let without = blob(false);
    let s = scene(3);
    let mut d = Decision::from_blob(ObuConfig::PAPER, &with).expect("valid blob");
    assert!(
        d.tick(&inputs(&s, 0)).q_f32.is_none(),
        "check is off by default"
    );
    d.set_float_check(true);
    assert!(d.tick(&inputs(&s, 1)).q_f32.is_some());
    let mut d = Decision::from_blob(ObuConfig::PAPER, &without).expect("valid blob");
    d.set_float_check(true);
    assert!(
        d.tick(&inputs(&s, 0)).q_f32.is_none(),
        "blob has no f32 section"
    );
}

/// Host side of one tick: the frames a host sends for `s`, in the order FORMAT.md gives.
fn frames_of(s: &Scene, tick: u32) -> Vec<Vec<u8>> {
    let mut detections = ObjectList::new();
    for o in &s.detections {
        detections.push(*o).expect("capacity");
    }
    let mut messages = vec![WireMessage::SensorFrame {
        tick,
        ego: s.ego,
        detections,
    }];
    messages.extend(s.bsms.iter().copied().map(WireMessage::V2xBsm));
    messages.extend(s.cpms.iter().cloned().map(WireMessage::V2xCpm));
    messages.push(WireMessage::EndOfTick { tick });
    messages
        .iter()
        .map(|m| {
            let mut buf = vec![0u8; civs_firmware::config::MAX_FRAME];
            let n = wire::encode(m, &mut buf).expect("encode");
            buf.truncate(n);
            buf
        })
        .collect()
}

#[test]
fn decisions_over_the_wire_equal_decisions_in_process() {
    let blob = blob(true);
    let mut direct = Decision::from_blob(ObuConfig::PAPER, &blob).expect("valid blob");
    let mut device = Decision::from_blob(ObuConfig::PAPER, &blob).expect("valid blob");
    let mut inbox: Box<Inbox> = Box::new(Inbox::new());
    for tick in 0..20 {
        let s = scene(tick);
        let expected: TickOutcome = direct.tick(&inputs(&s, tick));
        let mut got = None;
        for frame in frames_of(&s, tick) {
            let (message, used) = wire::decode(&frame).expect("decode");
            assert_eq!(used, frame.len());
            if let InboxEvent::TickReady { tick: ready } = inbox.accept(message) {
                assert_eq!(ready, tick);
                let i = inbox.inputs().expect("inputs of a ready tick");
                got = Some(device.tick(&i));
            }
        }
        assert_eq!(got.as_ref(), Some(&expected), "tick {tick}");
    }
}

//! The scripted scene the Cortex-M4F image and its host twin replay: a fixed, seeded street.
//!
//! The ego (station 1) drives east at 10 m/s. Ahead in its lane, 10 m on, a 12 m truck shadows
//! the cells straight ahead beyond it: there drive a connected car 40 m ahead (station 2, a CPM
//! sender) and one 60 m ahead (station 3), and a parked car 65 m ahead that the CPMs report —
//! Occluded cells with BSM / CPM flags and an object from a CPM. Around them: a cyclist and a
//! pedestrian on the right, cars approaching on the left (12 m and 20 m off the ego's lane), and connected
//! vehicles whose number grows
//! by [`BSM_SENDERS_PER_TICK`] each tick, so the heard load — and ψ — rises from level 1 to 5
//! (75 BSMs of 300 B are ψ 2, 163 are ψ 5 with the paper's thresholds). Three of them send CPMs.
//! One tick number is skipped, to replay a gap in the window. Positions and confidences carry
//! seeded jitter, so the scene is a function of [`SEED`].

use civs_firmware::config::{MAX_FRAME, SENSOR_INFO_PERIOD_TICKS};
use civs_firmware::messages::{Bsm, Cpm, ObjectClass, ObjectList, PerceivedObject, Pose};
use civs_firmware::wire::{self, EncodeError, WireMessage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Seed of the scene's jitter.
pub const SEED: u64 = 0x0C1F_5E4E;
/// Ticks in the script.
pub const TICKS: u32 = 32;
/// The first tick number.
pub const FIRST_TICK: u32 = 100;
/// The tick number left out (a gap of one tick in the window).
pub const SKIPPED_TICK: u32 = 120;
/// Connected vehicles added per tick.
pub const BSM_SENDERS_PER_TICK: usize = 6;
/// Stations that also send CPMs (ids 2, 3, 4).
const CPM_SENDERS: u32 = 3;
const EGO: u32 = 1;
const EGO_SPEED: f32 = 10.0;

fn object(id: u16, class: ObjectClass, ahead: f32, left: f32, size: (f32, f32)) -> PerceivedObject {
    PerceivedObject {
        id,
        class,
        ahead,
        left,
        heading: 0.0,
        speed: 0.0,
        length: size.0,
        width: size.1,
        confidence: 90,
    }
}

const CAR: (f32, f32) = (4.54, 1.76);
const TRUCK: (f32, f32) = (12.0, 2.5);

/// The frames of every tick, jittered by draws from `rng`.
pub fn frames(rng: &mut impl Rng) -> Vec<WireMessage> {
    let mut frames = Vec::new();
    let ticks = (FIRST_TICK..)
        .filter(|&t| t != SKIPPED_TICK)
        .take(TICKS as usize);
    for (i, tick) in ticks.enumerate() {
        let x = EGO_SPEED * 0.1 * (tick - FIRST_TICK) as f32;
        let ego = Bsm {
            station: EGO,
            tick,
            pose: Pose {
                x,
                y: 0.0,
                heading: 0.0,
            },
            speed: EGO_SPEED,
            acceleration: 0.0,
        };
        let mut jitter = |m: f32| rng.gen_range(-m..m);

        // Local detections (ego frame): the truck ahead, a cyclist and a pedestrian on the right,
        // two approaching cars on the left; the cars behind the truck are not among them.
        let mut local = vec![
            object(
                1,
                ObjectClass::Truck,
                10.0 + jitter(0.3),
                jitter(0.1),
                TRUCK,
            ),
            object(
                2,
                ObjectClass::Bicycle,
                20.0 + jitter(0.3),
                -4.0,
                (1.8, 0.6),
            ),
            object(
                3,
                ObjectClass::Pedestrian,
                8.0,
                -6.5 + jitter(0.2),
                (0.5, 0.5),
            ),
            object(4, ObjectClass::Car, 30.0 - 2.0 * i as f32, 12.0, CAR),
            object(5, ObjectClass::Car, 55.0 - 2.0 * i as f32, 20.0, CAR),
        ];
        local.retain(|o| o.ahead > -10.0);
        for o in &mut local {
            o.confidence = 80 + rng.gen_range(0..20);
        }
        frames.push(WireMessage::SensorFrame {
            tick,
            ego,
            detections: local.iter().copied().collect(),
        });

        // Connected vehicles: station 2.. , spread over the 300 m range, ahead and behind.
        let senders = BSM_SENDERS_PER_TICK * i;
        for k in 0..senders {
            let station = 2 + k as u32;
            let (sx, sy) = match station {
                2 => (x + 40.0, 0.0),   // the hidden car behind the truck
                3 => (x + 60.0, 3.5),   // beyond the truck, oncoming
                4 => (x + 50.0, -20.0), // on a side street to the right
                _ => (
                    x + rng.gen_range(-290.0..290.0),
                    rng.gen_range(-290.0..290.0),
                ),
            };
            let pose = Pose {
                x: sx,
                y: sy,
                heading: if sy == 3.5 {
                    core::f32::consts::PI
                } else {
                    0.0
                },
            };
            let bsm = Bsm {
                station,
                tick,
                pose,
                speed: 8.0,
                acceleration: 0.0,
            };
            if station < 2 + CPM_SENDERS {
                frames.push(WireMessage::V2xCpm(cpm_of(&bsm, &ego, rng)));
            } else {
                frames.push(WireMessage::V2xBsm(bsm));
            }
        }
        frames.push(WireMessage::EndOfTick { tick });
    }
    frames
}

/// A CPM of `sender`: what it perceives of the ego's street, in its own frame.
fn cpm_of(sender: &Bsm, ego: &Bsm, rng: &mut impl Rng) -> Cpm {
    let mut objects = ObjectList::new();
    // The world points it reports: the ego, the truck, and a parked car 65 m ahead of the ego.
    let world = [
        (ego.pose.x, ego.pose.y),
        (ego.pose.x + 10.0, 0.0),
        (ego.pose.x + 65.0, -3.0 + rng.gen_range(-0.2..0.2)),
    ];
    for (n, &(wx, wy)) in world.iter().enumerate() {
        let (ahead, left) = sender.pose.to_local(wx, wy);
        let mut o = object(10 + n as u16, ObjectClass::Car, ahead, left, CAR);
        o.confidence = 70 + rng.gen_range(0..30);
        // Capacity 64; three objects always fit.
        let _ = objects.push(o);
    }
    Cpm {
        station: sender.station,
        tick: sender.tick,
        pose: sender.pose,
        speed: sender.speed,
        sensor_info: sender.tick.is_multiple_of(SENSOR_INFO_PERIOD_TICKS),
        objects,
    }
}

/// The script bytes: every frame of the scene seeded with [`SEED`], framed as on the wire.
pub fn script() -> Result<Vec<u8>, EncodeError> {
    let mut bytes = Vec::new();
    let mut frame = vec![0u8; MAX_FRAME];
    for message in frames(&mut ChaCha8Rng::seed_from_u64(SEED)) {
        let len = wire::encode(&message, &mut frame)?;
        bytes.extend_from_slice(&frame[..len]);
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use civs_firmware::config::ObuConfig;
    use civs_firmware::obu::{Inbox, InboxEvent};
    use civs_firmware::policy::Decision;
    use civs_firmware::projection::{Category, Local};

    /// The projection and ψ of every tick, through the firmware's inbox and stages.
    fn projected() -> Vec<(u32, [Category; 15], u8)> {
        let blob = civs_model::random_blob(crate::assets::BLOB_SEED, 8, false).unwrap();
        let decision = Decision::from_blob(ObuConfig::PAPER, &blob).unwrap();
        let mut inbox: Box<Inbox> = Box::default();
        let mut out = Vec::new();
        for m in frames(&mut ChaCha8Rng::seed_from_u64(SEED)) {
            if let InboxEvent::TickReady { tick } = inbox.accept(m) {
                let inputs = inbox.inputs().unwrap();
                out.push((
                    tick,
                    decision.project(&inputs),
                    decision.estimate_load(&inputs).level(),
                ));
            }
        }
        out
    }

    #[test]
    fn the_scene_is_a_function_of_its_seed() {
        assert_eq!(script().unwrap(), script().unwrap());
        let other = frames(&mut ChaCha8Rng::seed_from_u64(SEED + 1));
        assert_ne!(frames(&mut ChaCha8Rng::seed_from_u64(SEED)), other);
        assert_eq!(
            other.len(),
            frames(&mut ChaCha8Rng::seed_from_u64(SEED)).len()
        );
    }

    #[test]
    fn thirty_two_ticks_with_one_gap() {
        let ticks: Vec<u32> = projected().iter().map(|p| p.0).collect();
        assert_eq!(ticks.len(), 32);
        assert_eq!(
            (ticks[0], ticks[19], ticks[20], ticks[31]),
            (100, 119, 121, 132)
        );
    }

    #[test]
    fn psi_climbs_through_all_five_levels() {
        // Tick i carries 6 i connected vehicles: 3 CPMs (121 + 3·35 B, +35 on full seconds) and
        // 6 i − 3 BSMs of 300 B. ψ 2 needs 22 500 B: i = 13 gives 75 BSMs + 3 CPMs.
        let psi: Vec<u8> = projected().iter().map(|p| p.2).collect();
        assert!(psi.windows(2).all(|w| w[0] <= w[1]), "{psi:?}");
        assert_eq!(psi[0], 1);
        assert_eq!(psi[12], 1);
        assert_eq!(psi[13], 2);
        assert_eq!(psi[31], 5);
        assert!((1..=5).all(|l| psi.contains(&l)), "{psi:?}");
    }

    #[test]
    fn the_truck_hides_the_cells_ahead_that_cpms_fill_in() {
        // The truck's outline (10 ± 6 m ahead, ± 1.25 m) spans ± 17° of the 36° slice 2 from 4 m
        // on, so rings 1 and 2 of slice 2 (cells 7 and 12) are Occluded. In ring 1 drives station
        // 2 (a CPM sender, 40 m); in ring 2 station 3 (a CPM sender, 60 m) and the parked car
        // 65 m ahead that every CPM reports.
        for (tick, cells, _) in projected() {
            let senders = if tick == 100 { 0 } else { 1 };
            let ring1 = cells[SLICE_AHEAD + 5].meaning();
            let ring2 = cells[SLICE_AHEAD + 10].meaning();
            assert_eq!(ring1.local, Local::Occluded, "tick {tick}: {ring1:?}");
            assert_eq!(ring2.local, Local::Occluded, "tick {tick}: {ring2:?}");
            if senders > 0 {
                assert!(ring1.cpm && !ring1.cpm_object, "tick {tick}: {ring1:?}");
                assert!(ring2.cpm && ring2.cpm_object, "tick {tick}: {ring2:?}");
                assert_eq!(cells[SLICE_AHEAD + 10], Category::OccludedBsmCpmCpmObject);
            }
        }
    }

    const SLICE_AHEAD: usize = 2;

    #[test]
    fn the_random_network_takes_both_decisions() {
        let blob = civs_model::random_blob(
            crate::assets::BLOB_SEED,
            crate::assets::CALIBRATION_STATES,
            true,
        )
        .unwrap();
        let records = crate::compare::host_records(&blob, &script().unwrap()).unwrap();
        let transmits = records
            .iter()
            .filter(|r| r.verdict == civs_replay::record::Verdict::Transmit)
            .count();
        // 15 Transmit and 17 Discard today; any split with both keeps the comparison meaningful.
        assert_eq!(records.len(), 32);
        assert!(
            0 < transmits && transmits < 32,
            "{transmits} Transmits of 32"
        );
    }
}

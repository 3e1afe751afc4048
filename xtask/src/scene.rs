//! The scripted scene the Cortex-M4F image and its host twin replay: a fixed, seeded street.
//!
//! The ego (station 1) drives east at 10 m/s. Ahead in its lane, 15 m on, a truck hides what is
//! behind it: a car 40 m ahead that the ego cannot see but that connected vehicles report in
//! their CPMs (an Occluded cell with an object from a CPM). Around them: a cyclist and a
//! pedestrian on the right, cars in the oncoming lane, and connected vehicles whose number grows
//! by [`BSM_SENDERS_PER_TICK`] each tick, so the heard load — and ψ — rises from level 1 to 5
//! (75 BSMs of 300 B are ψ 2, 163 are ψ 5 with the paper's thresholds). Three of them send CPMs.
//! One tick number is skipped, to replay a gap in the window. Positions and confidences carry
//! seeded jitter, so the scene is a function of [`SEED`].

use civs_firmware::messages::{Bsm, Cpm, ObjectClass, ObjectList, PerceivedObject, Pose};
use civs_firmware::config::MAX_FRAME;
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

/// The frames of every tick.
pub fn frames() -> Vec<WireMessage> {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let mut frames = Vec::new();
    let ticks = (FIRST_TICK..).filter(|&t| t != SKIPPED_TICK).take(TICKS as usize);
    for (i, tick) in ticks.enumerate() {
        let x = EGO_SPEED * 0.1 * (tick - FIRST_TICK) as f32;
        let ego = Bsm {
            station: EGO,
            tick,
            pose: Pose { x, y: 0.0, heading: 0.0 },
            speed: EGO_SPEED,
            acceleration: 0.0,
        };
        let mut jitter = |m: f32| rng.gen_range(-m..m);

        // Local detections (ego frame): the truck ahead, a cyclist and a pedestrian on the right,
        // two oncoming cars; the car behind the truck is not among them (it is hidden).
        let mut local = vec![
            object(1, ObjectClass::Truck, 15.0 + jitter(0.3), 0.3 + jitter(0.1), TRUCK),
            object(2, ObjectClass::Bicycle, 20.0 + jitter(0.3), -4.0, (1.8, 0.6)),
            object(3, ObjectClass::Pedestrian, 8.0, -6.5 + jitter(0.2), (0.5, 0.5)),
            object(4, ObjectClass::Car, 30.0 - 2.0 * i as f32, 3.5, CAR),
            object(5, ObjectClass::Car, 55.0 - 2.0 * i as f32, 3.5, CAR),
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
                3 => (x + 60.0, 3.5),   // oncoming, beyond the truck
                4 => (x + 50.0, -20.0), // on a side street to the right
                _ => (x + rng.gen_range(-290.0..290.0), rng.gen_range(-290.0..290.0)),
            };
            let pose = Pose { x: sx, y: sy, heading: if sy == 3.5 { core::f32::consts::PI } else { 0.0 } };
            let bsm = Bsm { station, tick, pose, speed: 8.0, acceleration: 0.0 };
            if station < 2 + CPM_SENDERS {
                frames.push(WireMessage::V2xCpm(cpm_of(&bsm, &ego, &mut rng)));
            } else {
                frames.push(WireMessage::V2xBsm(bsm));
            }
        }
        frames.push(WireMessage::EndOfTick { tick });
    }
    frames
}

/// A CPM of `sender`: what it perceives of the ego's street, in its own frame.
fn cpm_of(sender: &Bsm, ego: &Bsm, rng: &mut ChaCha8Rng) -> Cpm {
    let mut objects = ObjectList::new();
    // The world points it reports: the ego, the truck, and a parked car 65 m ahead of the ego.
    let world = [
        (ego.pose.x, ego.pose.y),
        (ego.pose.x + 15.0, 0.3),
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
        sensor_info: sender.tick % 10 == 0,
        objects,
    }
}

/// The script bytes: every frame, framed as on the wire.
pub fn script() -> Result<Vec<u8>, EncodeError> {
    let mut bytes = Vec::new();
    let mut frame = vec![0u8; MAX_FRAME];
    for message in frames() {
        let len = wire::encode(&message, &mut frame)?;
        bytes.extend_from_slice(&frame[..len]);
    }
    Ok(bytes)
}

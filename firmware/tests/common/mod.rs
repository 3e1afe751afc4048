//! Scene builders shared by the integration tests.
#![allow(dead_code)]

use civs_firmware::messages::{Bsm, Cpm, ObjectClass, ObjectList, PerceivedObject, Pose};

/// The paper's connected vehicle: 4.54 m × 1.76 m.
pub const CAR_LENGTH: f32 = 4.54;
/// The paper's connected vehicle width.
pub const CAR_WIDTH: f32 = 1.76;

/// A detection centred at (ahead, left), aligned with the ego, `length` × `width`.
pub fn object(ahead: f32, left: f32, length: f32, width: f32) -> PerceivedObject {
    PerceivedObject {
        id: 0,
        class: ObjectClass::Car,
        ahead,
        left,
        heading: 0.0,
        speed: 0.0,
        length,
        width,
        confidence: 90,
    }
}

/// A paper-sized car centred at (ahead, left), aligned with the ego.
pub fn car(ahead: f32, left: f32) -> PerceivedObject {
    object(ahead, left, CAR_LENGTH, CAR_WIDTH)
}

/// A BSM of `station` at world (x, y) with `heading`.
pub fn bsm(station: u32, x: f32, y: f32, heading: f32) -> Bsm {
    Bsm {
        station,
        tick: 0,
        pose: Pose { x, y, heading },
        speed: 10.0,
        acceleration: 0.0,
    }
}

/// The ego at the world origin, heading east (so the ego frame is the world frame).
pub fn ego_at_origin() -> Bsm {
    bsm(1, 0.0, 0.0, 0.0)
}

/// A CPM of `station` at world (x, y) with `heading`, reporting `objects` in its own frame.
pub fn cpm(station: u32, x: f32, y: f32, heading: f32, objects: &[PerceivedObject]) -> Cpm {
    let mut list = ObjectList::new();
    for o in objects {
        list.push(*o).unwrap();
    }
    Cpm {
        station,
        tick: 0,
        pose: Pose { x, y, heading },
        speed: 10.0,
        sensor_info: false,
        objects: list,
    }
}

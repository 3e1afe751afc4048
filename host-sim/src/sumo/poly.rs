//! SUMO additional-file shapes (`<poly>`, `<poi>`, as written by polyconvert or netedit) →
//! static occluders.
//!
//! Which shapes occlude (SUMO types are free text; polyconvert writes OSM keys such as
//! `building`, `building.yes`, `natural.tree`, `highway.street_lamp`):
//! - a `<poly>` whose type contains `building` → a building (class `None`);
//! - a `<poly>` or `<poi>` whose type contains one of [`FURNITURE_WORDS`] → street furniture
//!   (`Some(StaticObstacle)`); a `<poi>` becomes a square of its `width` (default
//!   [`DEFAULT_POI_SIZE_M`]), a tree an octagon of that diameter;
//! - everything else (landuse, water, parking areas, …) lies on the ground and is skipped.
//!
//! Shapes given in geo-coordinates (`geo="1"`, or `lon`/`lat` on a poi) are rejected with an
//! error: convert them to network coordinates with polyconvert first.

use std::path::Path;

use civs_firmware::messages::ObjectClass;
use quick_xml::events::Event;

use super::xml::{Attrs, XmlFile};
use super::SumoError;
use crate::world::{Obstacle, Point};

/// Type substrings that mark street furniture.
pub const FURNITURE_WORDS: [&str; 10] = [
    "tree", "pole", "sign", "lamp", "bus_stop", "shelter", "hydrant", "bollard", "post", "signal",
];
/// Footprint of a `<poi>` without `width`, metres.
pub const DEFAULT_POI_SIZE_M: f32 = 0.6;

/// Read every occluding shape of an additional file, in file order.
pub fn read_obstacles(path: &Path) -> Result<Vec<Obstacle>, SumoError> {
    let mut file = XmlFile::open(path)?;
    let mut obstacles = Vec::new();
    let mut buf = Vec::new();
    loop {
        let event = file.next_event(&mut buf)?;
        match event {
            Event::Start(ref e) | Event::Empty(ref e) => match e.name().as_ref() {
                b"poly" => {
                    let attrs = Attrs::of(e, &file)?;
                    if let Some(o) = read_poly(&attrs, &file)? {
                        obstacles.push(o);
                    }
                }
                b"poi" => {
                    let attrs = Attrs::of(e, &file)?;
                    if let Some(o) = read_poi(&attrs, &file)? {
                        obstacles.push(o);
                    }
                }
                _ => {}
            },
            Event::Eof => break,
            _ => {}
        }
        buf.clear();
    }
    Ok(obstacles)
}

/// The occluder class of a SUMO shape type, or `None` for a shape that does not occlude.
fn class_of(kind: &str, is_poly: bool) -> Option<Option<ObjectClass>> {
    let kind = kind.to_ascii_lowercase();
    if is_poly && kind.contains("building") {
        Some(None)
    } else if FURNITURE_WORDS.iter().any(|w| kind.contains(w)) {
        Some(Some(ObjectClass::StaticObstacle))
    } else {
        None
    }
}

fn read_poly(attrs: &Attrs, file: &XmlFile) -> Result<Option<Obstacle>, SumoError> {
    let Some(class) = class_of(attrs.get("type").unwrap_or(""), true) else {
        return Ok(None);
    };
    if matches!(attrs.get("geo"), Some("1" | "true")) {
        return Err(file.error(format!(
            "<poly id=\"{}\"> is in geo-coordinates; convert it to network coordinates with polyconvert",
            attrs.get("id").unwrap_or("?")
        )));
    }
    let mut outline: Vec<Point> = attrs
        .shape("shape", 3, file)?
        .into_iter()
        .map(|(x, y)| (x as f32, y as f32))
        .collect();
    if outline.len() > 3 && outline.first() == outline.last() {
        outline.pop();
    }
    if signed_area(&outline) < 0.0 {
        outline.reverse();
    }
    Ok(Some(Obstacle { outline, class }))
}

fn read_poi(attrs: &Attrs, file: &XmlFile) -> Result<Option<Obstacle>, SumoError> {
    let kind = attrs.get("type").unwrap_or("");
    let Some(class) = class_of(kind, false) else {
        return Ok(None);
    };
    if attrs.get("x").is_none() && (attrs.get("lon").is_some() || attrs.get("lat").is_some()) {
        return Err(file.error(format!(
            "<poi id=\"{}\"> is in geo-coordinates; convert it to network coordinates with polyconvert",
            attrs.get("id").unwrap_or("?")
        )));
    }
    let (x, y) = (attrs.num("x", file)? as f32, attrs.num("y", file)? as f32);
    let size = attrs
        .num_opt("width", file)?
        .map_or(DEFAULT_POI_SIZE_M, |w| w as f32);
    let r = size * 0.5;
    let outline = if kind.to_ascii_lowercase().contains("tree") {
        (0..8)
            .map(|i| {
                let a = i as f32 * std::f32::consts::FRAC_PI_4;
                (x + r * a.cos(), y + r * a.sin())
            })
            .collect()
    } else {
        vec![
            (x - r, y - r),
            (x + r, y - r),
            (x + r, y + r),
            (x - r, y + r),
        ]
    };
    Ok(Some(Obstacle { outline, class }))
}

fn signed_area(poly: &[Point]) -> f32 {
    let n = poly.len();
    (0..n)
        .map(|i| poly[i].0 * poly[(i + 1) % n].1 - poly[(i + 1) % n].0 * poly[i].1)
        .sum::<f32>()
        * 0.5
}

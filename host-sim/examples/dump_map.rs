//! Print a built-in map as plain text, one element a line, for plotting or inspection, and
//! time the built-in traffic on it.
//!
//! ```text
//! cargo run -p civs-sim --release --example dump_map -- town02 [connected] > town02.txt
//! ```
//!
//! Lines: `bounds x0 y0 x1 y1`, `junction id x y control`, `lane id width speed x y x y …`,
//! `obstacle class x y x y …` (class `building` or `furniture`); then the traffic after 160 s
//! at the given number of connected cars (default 200, seed 1), `agent id kind x y heading
//! length width`, and on standard error the traffic's mean step time.

use std::time::Instant;

use civs_sim::map::builtin;
use civs_sim::traffic::{BuiltinTraffic, TrafficConfig};
use civs_sim::world::TrafficSource;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let name = args.next().unwrap_or_else(|| "town02".into());
    let connected: usize = match args.next() {
        Some(n) => n
            .parse()
            .map_err(|e| format!("connected cars `{n}`: {e}"))?,
        None => 200,
    };
    let map = builtin(&name)?;
    let ((x0, y0), (x1, y1)) = map.bounds;
    println!("bounds {x0} {y0} {x1} {y1}");
    for j in &map.junctions {
        println!(
            "junction {} {} {} {:?}",
            j.id, j.center.0, j.center.1, j.control
        );
    }
    let points = |pts: &[(f32, f32)]| {
        pts.iter()
            .map(|p| format!("{} {}", p.0, p.1))
            .collect::<Vec<_>>()
            .join(" ")
    };
    for l in &map.lanes {
        println!(
            "lane {} {} {} {}",
            l.id,
            l.width,
            l.speed_limit,
            points(&l.shape)
        );
    }
    for o in &map.obstacles {
        let class = if o.class.is_some() {
            "furniture"
        } else {
            "building"
        };
        println!("obstacle {class} {}", points(&o.outline));
    }
    let cfg = TrafficConfig {
        connected,
        ..TrafficConfig::default()
    };
    let mut traffic = BuiltinTraffic::new(&map, &cfg, 1)?;
    let ticks = 1600;
    let start = Instant::now();
    for _ in 0..ticks {
        traffic.step(0.1)?;
    }
    let per_step = start.elapsed().as_secs_f64() / ticks as f64;
    for a in traffic.agents() {
        let p = a.pose;
        println!(
            "agent {} {:?} {} {} {} {} {}",
            a.id, a.kind, p.x, p.y, p.heading, a.length, a.width
        );
    }
    eprintln!(
        "{}: {} agents, {:.1} µs per 100 ms step ({:.0}× real time for traffic alone)",
        traffic.describe(),
        traffic.agents().len(),
        per_step * 1e6,
        0.1 / per_step
    );
    Ok(())
}

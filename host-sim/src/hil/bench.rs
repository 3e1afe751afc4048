//! `civs bench udp`: round trips between the host and one `civs-obu` over UDP — a ping, and a
//! whole tick (inputs out, decision back) — with p50 / p99 / p99.9, the decisions per second one
//! OBU sustains in lock-step, and the in-process decision time of the same tick beside them,
//! whole and stage by stage (projection, ψ, window, int8 forward, f32 forward, decide + CPM).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;

use civs_firmware::config::{ObuConfig, MAX_FRAME};
use civs_firmware::messages::{Bsm, Cpm, Cpms, ObjectClass, ObjectList, PerceivedObject, Pose};
use civs_firmware::policy::{Decision, TickInputs};
use civs_firmware::wire::{self, WireMessage};
use civs_hil::{ObuLink, ObuProcess};

/// `civs bench udp`.
#[derive(Debug, Clone, Args)]
pub struct BenchUdpArgs {
    /// Model blob [default: seeded random weights].
    #[arg(long, value_name = "FILE")]
    pub model: Option<PathBuf>,
    /// An OBU already running (another namespace, a device) instead of starting one here.
    #[arg(long, value_name = "ADDR")]
    pub connect: Option<SocketAddr>,
    /// Round trips per measurement.
    #[arg(long, default_value_t = 5000)]
    pub rounds: usize,
    /// Local detections in the benchmark tick.
    #[arg(long, default_value_t = 16)]
    pub detections: usize,
    /// BSMs received in the benchmark tick.
    #[arg(long, default_value_t = 20)]
    pub bsms: usize,
    /// CPMs (8 objects each) received in the benchmark tick.
    #[arg(long, default_value_t = 4)]
    pub cpms: usize,
    /// Also write the figures as JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// The host polls for answers without blocking this long before sleeping on its socket
    /// (0: sleep at once) [default: civs-hil's `link::DEFAULT_SPIN`].
    #[arg(long, value_name = "US")]
    pub spin_us: Option<u64>,
    /// Passed to the `civs-obu` started here as `--spin-us` [default: its own].
    #[arg(long, value_name = "US")]
    pub obu_spin_us: Option<u64>,
    /// Send a tick's datagrams one `send` each, as before batching (for comparison).
    #[arg(long)]
    pub one_send_per_datagram: bool,
    /// The `civs-obu` program [default: beside this executable, or $CIVS_OBU].
    #[arg(long, value_name = "FILE")]
    pub obu_bin: Option<PathBuf>,
}

/// Ticks in flight in the pipelined throughput measurement (4 ticks of the benchmark are about
/// 100 datagrams: well within a default UDP receive buffer).
pub const PIPELINE: usize = 4;

/// Percentiles of a sample of durations, microseconds.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Percentiles {
    /// Samples.
    pub n: usize,
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Largest.
    pub max_us: f64,
    /// Mean.
    pub mean_us: f64,
}

/// The nearest-rank percentiles of `samples` (sorted here).
pub fn percentiles(samples: &mut [Duration]) -> Percentiles {
    samples.sort_unstable();
    let n = samples.len();
    let us = |d: Duration| d.as_secs_f64() * 1e6;
    // Nearest rank: the smallest sample with at least p·n samples at or below it.
    let rank = |p: f64| {
        let k = ((p * n as f64).ceil() as usize).clamp(1, n.max(1));
        samples.get(k - 1).copied().map_or(0.0, us)
    };
    let total: f64 = samples.iter().copied().map(us).sum();
    Percentiles {
        n,
        p50_us: rank(0.50),
        p99_us: rank(0.99),
        p999_us: rank(0.999),
        max_us: samples.last().copied().map_or(0.0, us),
        mean_us: if n == 0 { 0.0 } else { total / n as f64 },
    }
}

fn object(k: usize) -> PerceivedObject {
    let a = k as f32;
    PerceivedObject {
        id: k as u16,
        class: ObjectClass::Car,
        ahead: 5.0 + 4.0 * a,
        left: (a * 1.3) % 7.0 - 3.5,
        heading: 0.1 * a,
        speed: 4.0,
        length: 4.54,
        width: 1.76,
        confidence: 80,
    }
}

fn bsm(station: u32, tick: u32) -> Bsm {
    let s = station as f32;
    Bsm {
        station,
        tick,
        pose: Pose {
            x: 10.0 * s,
            y: 3.0 * s,
            heading: 0.2 * s,
        },
        speed: 8.0,
        acceleration: 0.0,
    }
}

fn list(n: usize) -> ObjectList {
    (0..n.min(ObjectList::new().capacity()))
        .map(object)
        .collect()
}

/// The benchmark tick's messages (the ego is station 1).
fn tick(t: u32, a: &BenchUdpArgs) -> Vec<WireMessage> {
    let mut m = vec![WireMessage::SensorFrame {
        tick: t,
        ego: bsm(1, t),
        detections: list(a.detections),
    }];
    m.extend((0..a.bsms).map(|k| WireMessage::V2xBsm(bsm(2 + k as u32, t))));
    m.extend((0..a.cpms).map(|k| {
        let b = bsm(2 + k as u32, t);
        WireMessage::V2xCpm(Cpm {
            station: b.station,
            tick: t,
            pose: b.pose,
            speed: b.speed,
            sensor_info: false,
            objects: list(8),
        })
    }));
    m.push(WireMessage::EndOfTick { tick: t });
    m
}

fn frames(messages: &[WireMessage]) -> anyhow::Result<Vec<Vec<u8>>> {
    messages
        .iter()
        .map(|m| {
            let mut out = vec![0u8; MAX_FRAME];
            let n = wire::encode(m, &mut out)?;
            out.truncate(n);
            Ok(out)
        })
        .collect()
}

/// The figures of one `civs bench udp`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct UdpBench {
    /// The machine.
    pub machine: String,
    /// Where the OBU ran.
    pub obu: String,
    /// Datagrams and bytes of one benchmark tick.
    pub tick_datagrams: usize,
    /// Bytes of one benchmark tick (frames).
    pub tick_bytes: usize,
    /// Ping → Pong.
    pub ping: Percentiles,
    /// A whole tick: first input datagram sent → `Decision` received.
    pub tick_round_trip: Percentiles,
    /// `Decision::tick` on the same inputs in this process.
    pub in_process_decision: Percentiles,
    /// Its stages, one by one (the f32 forward pass when the blob has float weights).
    pub in_process_stages: Vec<(String, Percentiles)>,
    /// Lock-step ticks per second through one OBU (1 / mean tick round trip).
    pub decisions_per_second: f64,
    /// Ticks per second through one OBU with [`PIPELINE`] ticks in flight (what it sustains
    /// when the round trip is hidden).
    pub decisions_per_second_pipelined: f64,
}

/// Run the benchmark.
pub fn bench_udp(a: &BenchUdpArgs) -> anyhow::Result<UdpBench> {
    let (blob, path, _temp) = match &a.model {
        Some(p) => (civs_model::blob_file::read_blob_file(p)?, p.clone(), None),
        None => {
            let blob = civs_model::random_blob(1, 16, true)?;
            let p =
                std::env::temp_dir().join(format!("civs-bench-udp-{}.blob", std::process::id()));
            std::fs::write(&p, &blob)?;
            (blob, p.clone(), Some(super::TempFile(p)))
        }
    };
    let mut process = None;
    let addr = match a.connect {
        Some(addr) => addr,
        None => {
            let bin = a
                .obu_bin
                .clone()
                .unwrap_or_else(civs_hil::default_obu_binary);
            let extra: Vec<String> = a
                .obu_spin_us
                .map(|us| vec!["--spin-us".into(), us.to_string()])
                .unwrap_or_default();
            let p = ObuProcess::spawn(&bin, &[], "bench-obu", &path, "127.0.0.1:0", &extra)?;
            let addr = p.addr();
            process = Some(p);
            addr
        }
    };
    let mut link = ObuLink::connect("bench-obu", addr, Duration::from_secs(2))?;
    if let Some(us) = a.spin_us {
        link.set_spin(Duration::from_micros(us));
    }
    let batched = !a.one_send_per_datagram;
    link.reset()?;
    // A Transmit is followed by its CPM only when the tick has an object to report
    // (`policy::cpm_of`); the benchmark tick's detections all have finite positions.
    let cpm_follows = !list(a.detections).is_empty();
    let ping_frames: Vec<Vec<u8>> = (0..a.rounds as u32)
        .map(|n| frames(&[WireMessage::Ping { nonce: n }]).map(|mut f| f.remove(0)))
        .collect::<anyhow::Result<_>>()?;
    // Warm up both ends.
    for t in 0..200u32 {
        round_trip(&mut link, &frames(&tick(t, a))?, cpm_follows, batched)?;
    }
    let mut ping = Vec::with_capacity(a.rounds);
    for (n, f) in ping_frames.iter().enumerate() {
        let started = Instant::now();
        link.send_raw(f)?;
        loop {
            if let WireMessage::Pong { nonce } = link.recv()? {
                if nonce as usize == n {
                    break;
                }
            }
        }
        ping.push(started.elapsed());
    }
    let ticks: Vec<Vec<Vec<u8>>> = (0..a.rounds as u32)
        .map(|t| frames(&tick(1000 + t, a)))
        .collect::<anyhow::Result<_>>()?;
    let mut rtt = Vec::with_capacity(a.rounds);
    let all = Instant::now();
    for f in &ticks {
        rtt.push(round_trip(&mut link, f, cpm_follows, batched)?);
    }
    let wall = all.elapsed();
    // Pipelined: keep PIPELINE ticks in flight; replies come back in order.
    link.reset()?;
    let all = Instant::now();
    let mut in_flight = 0usize;
    for f in &ticks {
        send_tick(&link, f, batched)?;
        in_flight += 1;
        if in_flight == PIPELINE {
            await_decision(&mut link, cpm_follows)?;
            in_flight -= 1;
        }
    }
    for _ in 0..in_flight {
        await_decision(&mut link, cpm_follows)?;
    }
    let pipelined = all.elapsed();
    // The same ticks decided in this process.
    let mut decision = Decision::from_blob(ObuConfig::PAPER, &blob)
        .map_err(|e| anyhow::anyhow!("model blob {} refused: {e}", path.display()))?;
    let mut local = Vec::with_capacity(a.rounds);
    // And stage by stage, as `Decision::tick` composes them, on a second decision maker.
    let mut staged = Decision::from_blob(ObuConfig::PAPER, &blob)
        .map_err(|e| anyhow::anyhow!("model blob {} refused: {e}", path.display()))?;
    staged.set_float_check(true);
    let mut stages: [Vec<Duration>; 6] = Default::default();
    for t in 0..a.rounds as u32 {
        let m = tick(1000 + t, a);
        let (mut bsms, mut cpms, mut sensor) = (Vec::new(), Vec::new(), None);
        for msg in m {
            match msg {
                WireMessage::SensorFrame {
                    ego, detections, ..
                } => sensor = Some((ego, detections)),
                WireMessage::V2xBsm(b) => bsms.push(b),
                WireMessage::V2xCpm(c) => cpms.push(c),
                _ => {}
            }
        }
        let Some((ego, detections)) = sensor else {
            continue;
        };
        let inputs = TickInputs {
            tick: 1000 + t,
            ego,
            detections: &detections,
            bsms: &bsms,
            cpms: Cpms::Slice(&cpms),
        };
        let started = Instant::now();
        let outcome = decision.tick(&inputs);
        local.push(started.elapsed());
        std::hint::black_box(outcome);
        let mut clock = Instant::now();
        let mut lap = |k: usize| {
            let now = Instant::now();
            if let Some(v) = stages.get_mut(k) {
                v.push(now - clock);
            }
            clock = now;
        };
        let cells = staged.project(&inputs);
        lap(0);
        let psi = staged.estimate_load(&inputs);
        lap(1);
        staged.push_window(inputs.tick, cells, psi);
        lap(2);
        let q = staged.forward_i8();
        lap(3);
        let q_f32 = staged.forward_f32();
        lap(4);
        let action = civs_firmware::policy::decide(&q);
        let cpm = civs_firmware::policy::cpm_of(action, &inputs);
        lap(5);
        std::hint::black_box((q_f32, cpm));
    }
    // The f32 stage only times something when the blob has float weights.
    let has_f32 = staged.forward_f32().is_some();
    let names = [
        "projection",
        "network load ψ",
        "state window",
        "int8 forward",
        "f32 forward",
        "decide + CPM",
    ];
    let stages: Vec<(String, Percentiles)> = names
        .iter()
        .zip(stages.iter_mut())
        .filter(|(name, _)| has_f32 || **name != "f32 forward")
        .map(|(name, v)| (name.to_string(), percentiles(v)))
        .collect();
    let first = ticks.first().map_or(&[][..], Vec::as_slice);
    drop(process);
    Ok(UdpBench {
        machine: crate::console::machine_description(),
        obu: a.connect.map_or_else(
            || format!("civs-obu started here on {addr} (loopback)"),
            |c| format!("civs-obu at {c}"),
        ),
        tick_datagrams: first.len(),
        tick_bytes: first.iter().map(Vec::len).sum(),
        ping: percentiles(&mut ping),
        tick_round_trip: percentiles(&mut rtt),
        in_process_decision: percentiles(&mut local),
        in_process_stages: stages,
        decisions_per_second: a.rounds as f64 / wall.as_secs_f64().max(1e-9),
        decisions_per_second_pipelined: a.rounds as f64 / pipelined.as_secs_f64().max(1e-9),
    })
}

/// Send a tick's datagrams and wait for its `Decision` (and the `TransmitCpm` after a Transmit,
/// when `cpm_follows`).
fn round_trip(
    link: &mut ObuLink,
    frames: &[Vec<u8>],
    cpm_follows: bool,
    batched: bool,
) -> anyhow::Result<Duration> {
    let started = Instant::now();
    send_tick(link, frames, batched)?;
    Ok(await_decision(link, cpm_follows)? - started)
}

/// A tick's datagrams, in one `sendmmsg` when `batched`, else one `send` each.
fn send_tick(link: &ObuLink, frames: &[Vec<u8>], batched: bool) -> anyhow::Result<()> {
    if batched {
        link.send_all(frames)?;
    } else {
        for f in frames {
            link.send_raw(f)?;
        }
    }
    Ok(())
}

/// Wait for the next `Decision` (then its `TransmitCpm` after a Transmit, when the tick has an
/// object to report: `cpm_follows`); returns when the decision arrived.
fn await_decision(link: &mut ObuLink, cpm_follows: bool) -> anyhow::Result<Instant> {
    loop {
        if let WireMessage::Decision(d) = link.recv()? {
            let at = Instant::now();
            if cpm_follows && d.action == civs_firmware::messages::Action::Transmit {
                while !matches!(link.recv()?, WireMessage::TransmitCpm(_)) {}
            }
            return Ok(at);
        }
    }
}

/// `civs bench udp`: run, print a table, write the JSON.
pub fn main(a: &BenchUdpArgs) -> anyhow::Result<()> {
    let b = bench_udp(a)?;
    let build = crate::console::build_description();
    let row = |name: &str, p: &Percentiles| {
        format!(
            "| {name} | {} | {:.1} | {:.1} | {:.1} | {:.1} |\n",
            p.n, p.p50_us, p.p99_us, p.p999_us, p.max_us
        )
    };
    let mut out = format!(
        "civs bench udp: {}; machine: {}; {build}\n\
         tick: {} datagrams, {} bytes ({} detections, {} BSMs, {} CPMs of 8 objects)\n\n\
         | round trip | n | p50 µs | p99 µs | p99.9 µs | max µs |\n|---|---|---|---|---|---|\n",
        b.obu, b.machine, b.tick_datagrams, b.tick_bytes, a.detections, a.bsms, a.cpms
    );
    out += &row("ping → pong", &b.ping);
    out += &row("tick → decision (over UDP)", &b.tick_round_trip);
    out += &row("tick → decision (in process)", &b.in_process_decision);
    for (name, p) in &b.in_process_stages {
        out += &row(&format!("  in process: {name}"), p);
    }
    out += &format!(
        "\ndecisions per second through one civs-obu: lock-step {:.0}, with {PIPELINE} ticks in \
         flight {:.0}\n",
        b.decisions_per_second, b.decisions_per_second_pipelined
    );
    print!("{out}");
    if let Some(path) = &a.json {
        std::fs::write(path, serde_json::to_string_pretty(&b)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

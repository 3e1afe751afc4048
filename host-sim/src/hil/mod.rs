//! `civs hil`: host-in-the-loop runs. The world runs in lock-step; the first vehicles' decisions
//! (one per OBU at a time) are made by `civs-obu` processes over the wire, the rest in-process,
//! and every remote answer is checked against the in-process firmware ([`remote`]).
//!
//! A vehicle gets an OBU when it appears and one is free (vehicles are built in a fixed order,
//! so which vehicle gets which OBU is a function of the seed); when it leaves, its OBU is told
//! to forget its window and serves the next new vehicle. An OBU that does not answer within the
//! timeout, or whose socket fails, is reported by name and dropped; its vehicle goes on with the
//! in-process firmware, and the run goes on with the others.

pub mod bench;
pub mod remote;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use clap::Args;

use std::sync::atomic::{AtomicBool, Ordering};

use civs_firmware::qnet::{BlobError, Plan};
use civs_firmware::wire::isotp::CanFormat;
use civs_hil::bus::BusFaults;
use civs_hil::can::CanObuLink;
use civs_hil::{FaultInjector, FaultSpec, Link, ObuLink, ObuProcess, SpawnError};
use embedded_can::{Id, StandardId};

use crate::config::RunConfig;
use crate::protocols::drl::{Drl, Model};
use crate::protocols::ProtocolKind;
use crate::run_args::RunArgs;
use crate::sim::{self, ProtocolFactory, SimError, Simulation};

use remote::{ObuPool, ObuSlot, ObuStats, RemoteObu};

/// How the host reaches its OBUs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// One wire frame per UDP datagram.
    Udp,
    /// ISO-TP over CAN FD through SocketCAN.
    Can,
}

/// `civs hil`.
#[derive(Debug, Clone, Args)]
pub struct HilArgs {
    /// The run's keys (the protocol is always drl; without --model, seeded RANDOM weights are
    /// used: plumbing only).
    #[command(flatten)]
    pub run: RunArgs,
    /// `civs-obu` processes to start on loopback.
    #[arg(long, default_value_t = 1)]
    pub obus: usize,
    /// An OBU already running elsewhere (another host, a network namespace): its UDP address.
    /// Repeatable; used beside the --obus started here.
    #[arg(long, value_name = "ADDR")]
    pub connect: Vec<SocketAddr>,
    /// Transport to the OBUs.
    #[arg(long, value_enum, default_value_t = Transport::Udp)]
    pub transport: Transport,
    /// With --transport can: the SocketCAN interface the civs-obu processes and the host share
    /// (each OBU on its own identifier pair, 0x700 + 2i host → OBU and 0x701 + 2i back), or
    /// `mem`: one in-memory bus per OBU, the OBU sessions on threads of this process (no
    /// AF_CAN needed; not separate processes).
    #[arg(long, value_name = "IFACE", default_value = "mem")]
    pub can_iface: String,
    /// With --transport can: 64-byte CAN FD frames instead of classic 8-byte CAN.
    #[arg(long)]
    pub fd: bool,
    /// Faults on the host → OBU path, e.g. `loss=0.2,dup=0.05,reorder=0.05,corrupt=0.01`.
    #[arg(long, value_name = "SPEC", default_value = "")]
    pub faults: FaultSpec,
    /// How long to wait for an OBU's answer before declaring it lost, milliseconds.
    #[arg(long, value_name = "MS", default_value_t = 1000)]
    pub timeout_ms: u64,
    /// The `civs-obu` program [default: beside this executable, or $CIVS_OBU].
    #[arg(long, value_name = "FILE")]
    pub obu_bin: Option<PathBuf>,
    /// Also run and compare the f32 path (the blob needs float weights).
    #[arg(long)]
    pub float_check: bool,
}

/// A host-in-the-loop run's settings.
#[derive(Clone, Debug)]
pub struct HilOptions {
    /// The run (its protocol is treated as drl; `model: None` means random weights).
    pub config: RunConfig,
    /// `civs-obu` processes to start.
    pub obus: usize,
    /// OBUs already running (UDP).
    pub connect: Vec<SocketAddr>,
    /// How the host reaches the OBUs it starts.
    pub transport: Transport,
    /// With [`Transport::Can`]: the SocketCAN interface, or `mem` for in-memory buses with the
    /// OBU sessions on threads.
    pub can_iface: String,
    /// With [`Transport::Can`]: CAN FD frames.
    pub can_fd: bool,
    /// Faults on the host → OBU path.
    pub faults: FaultSpec,
    /// Wait for each answer at most this long.
    pub timeout: Duration,
    /// The `civs-obu` program.
    pub obu_binary: PathBuf,
    /// Compare the f32 path too.
    pub float_check: bool,
}

/// Why a host-in-the-loop run could not be done.
#[derive(Debug, thiserror::Error)]
pub enum HilError {
    /// The simulation failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// An OBU process could not be started.
    #[error(transparent)]
    Spawn(#[from] SpawnError),
    /// The model blob was refused.
    #[error("model blob {path} refused by the firmware")]
    Blob {
        /// The blob's path.
        path: String,
        /// The firmware's reason.
        #[source]
        source: BlobError,
    },
    /// Random weights could not be made.
    #[error("cannot make random weights")]
    RandomBlob(#[source] civs_model::QuantiseError),
    /// A file or socket operation failed.
    #[error("{what}")]
    Io {
        /// What was being done.
        what: String,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// A transport that this build cannot use.
    #[error("--transport {0}")]
    Transport(&'static str),
    /// No OBU at all.
    #[error("no OBU: give --obus N (N ≥ 1) or --connect ADDR")]
    NoObu,
}

/// Sets its flag when dropped.
struct StopOnDrop(Arc<AtomicBool>);

impl Drop for StopOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::SeqCst);
    }
}

/// What a host-in-the-loop run found.
#[derive(Clone, Debug)]
pub struct HilReport {
    /// Ticks simulated.
    pub ticks: u32,
    /// Per OBU.
    pub obus: Vec<ObuStats>,
    /// Whether the weights were random.
    pub random_weights: bool,
}

impl HilReport {
    /// Decisions compared, over all OBUs.
    pub fn decisions_checked(&self) -> u64 {
        self.obus.iter().map(|o| o.decisions_checked).sum()
    }

    /// Mismatches, over all OBUs.
    pub fn mismatches(&self) -> u64 {
        self.obus.iter().map(|o| o.mismatches).sum()
    }

    /// The OBUs lost during the run, by name.
    pub fn lost(&self) -> Vec<&str> {
        self.obus
            .iter()
            .filter(|o| o.lost.is_some())
            .map(|o| o.name.as_str())
            .collect()
    }

    /// The report as printed by `civs hil`.
    pub fn describe(&self) -> String {
        let mut s = String::new();
        for o in &self.obus {
            s += &format!(
                "{} {}: vehicles {:?}, {} ticks, {} decisions checked, {} mismatches",
                o.name, o.addr, o.vehicles, o.ticks, o.decisions_checked, o.mismatches
            );
            let i = &o.injected;
            s += &format!(
                "\n  injected on {} datagrams: {} lost, {} duplicated, {} pairs reordered, {} corrupted",
                i.offered, i.lost, i.duplicated, i.reordered, i.corrupted
            );
            s += &format!(
                "\n  OBU reported: {} frames rejected, {} other faults",
                o.reported_rejected_frames, o.reported_faults
            );
            if let Some(c) = &o.counters {
                s += &format!(
                    "\n  OBU counters: frames ok {}, decisions {}, truncated {}, bad magic {}, \
                     unsupported version {}, too long {}, bad CRC {}, bad payload {}, ISO-TP \
                     refused {}, ISO-TP aborted {}, unexpected messages {}, no sensor frame {}, \
                     tick mismatch {}, sensor frames replaced {}, dropped BSMs {}, dropped CPMs {}",
                    c.frames_ok,
                    c.decisions,
                    c.truncated,
                    c.bad_magic,
                    c.unsupported_version,
                    c.too_long,
                    c.bad_crc,
                    c.bad_payload,
                    c.isotp_refused,
                    c.isotp_aborted,
                    c.unexpected_messages,
                    c.no_sensor_frame,
                    c.tick_mismatch,
                    c.sensor_frames_replaced,
                    c.dropped_bsms,
                    c.dropped_cpms
                );
            }
            if let Some(why) = &o.lost {
                s += &format!("\n  LOST {why}");
            }
            for m in &o.mismatch_examples {
                s += &format!("\n  mismatch: {m}");
            }
            s += "\n";
        }
        s += &format!(
            "decisions checked: {}, mismatches: {}, OBUs lost: {}\n",
            self.decisions_checked(),
            self.mismatches(),
            self.lost().len()
        );
        s
    }
}

/// A temporary file removed when dropped.
struct TempFile(PathBuf);

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Run the world with `options`; `on_tick(t, processes)` is called after every tick with the
/// started OBU processes (a test kills one there).
pub fn run(
    options: &HilOptions,
    on_tick: &mut dyn FnMut(u32, &mut [ObuProcess]),
) -> Result<HilReport, HilError> {
    let mut config = options.config.clone();
    config.protocol = ProtocolKind::Drl;
    let io = |what: String| move |source| HilError::Io { what, source };
    let (blob, model_path, _temp) = match &config.model {
        Some(path) => {
            let blob = crate::protocols::drl::read_blob(path).map_err(SimError::from)?;
            (blob, path.clone(), None)
        }
        None => {
            let blob =
                civs_model::random_blob(config.seed, 16, true).map_err(HilError::RandomBlob)?;
            let path = std::env::temp_dir().join(format!(
                "civs-hil-random-{}-{}.blob",
                config.seed,
                std::process::id()
            ));
            std::fs::write(&path, &blob).map_err(io(format!("cannot write {}", path.display())))?;
            config.model = Some(path.clone());
            (blob, path.clone(), Some(TempFile(path)))
        }
    };
    let path_name = model_path.display().to_string();
    let plan = Plan::from_blob(&blob).map_err(|source| HilError::Blob {
        path: path_name.clone(),
        source,
    })?;
    let model = Model::from_blob(&blob, &path_name).map_err(SimError::from)?;
    if options.obus == 0 && options.connect.is_empty() {
        return Err(HilError::NoObu);
    }
    let extra: Vec<String> = if options.float_check {
        vec!["--float-check".into()]
    } else {
        Vec::new()
    };
    let mut processes = Vec::with_capacity(options.obus);
    let mut links: Vec<Box<dyn Link>> = Vec::new();
    let stop_bus_obus = Arc::new(AtomicBool::new(false));
    // Whichever way this function returns (an error included), the in-memory OBUs it started
    // stop once their bus is quiet.
    let _stop_on_return = StopOnDrop(Arc::clone(&stop_bus_obus));
    let mut bus_obus = Vec::new();
    match options.transport {
        Transport::Udp => {
            for i in 0..options.obus {
                processes.push(ObuProcess::spawn(
                    &options.obu_binary,
                    &[],
                    &format!("obu-{i}"),
                    &model_path,
                    "127.0.0.1:0",
                    &extra,
                )?);
            }
            for p in &processes {
                let name = format!("{} (pid {})", p.name(), p.pid());
                let link = ObuLink::connect(&name, p.addr(), options.timeout)
                    .map_err(io(format!("cannot open a UDP socket to {name}")))?;
                links.push(Box::new(link));
            }
        }
        Transport::Can => {
            let format = if options.can_fd {
                CanFormat::Fd
            } else {
                CanFormat::Classic
            };
            let shared_blob = Arc::new(blob.clone());
            for i in 0..options.obus {
                let (to_obu, from_obu) = can_ids(i)?;
                let name = format!("obu-{i}");
                if options.can_iface == "mem" {
                    let (host_end, obu_end) =
                        civs_hil::bus::bus(BusFaults::default(), i as u64, options.timeout);
                    bus_obus.push(
                        civs_hil::bus::spawn_obu(
                            Arc::clone(&shared_blob),
                            format,
                            obu_end,
                            (to_obu, from_obu),
                            0,
                            options.float_check,
                            Arc::clone(&stop_bus_obus),
                        )
                        .map_err(|source| HilError::Io {
                            what: format!("{name}: cannot start the thread of its in-memory OBU"),
                            source,
                        })?,
                    );
                    let place = format!(
                        "in-memory bus {i}, ids {:#x}/{:#x}",
                        0x700 + 2 * i,
                        0x701 + 2 * i
                    );
                    links.push(Box::new(CanObuLink::new(
                        &name, &place, host_end, format, to_obu, from_obu,
                    )));
                } else {
                    let (p, link) = socketcan_obu(options, &name, i, &model_path, &extra, format)?;
                    processes.push(p);
                    links.push(link);
                }
            }
        }
    }
    for (i, a) in options.connect.iter().enumerate() {
        let name = format!("remote-{i}");
        let link = ObuLink::connect(&name, *a, options.timeout)
            .map_err(io(format!("cannot open a UDP socket to {name} at {a}")))?;
        links.push(Box::new(link));
    }
    let slots: Vec<ObuSlot> = links
        .into_iter()
        .enumerate()
        .map(|(index, link)| ObuSlot {
            index,
            link,
            faults: FaultInjector::new(options.faults, config.seed, index as u64),
        })
        .collect();
    let pool = Arc::new(ObuPool::new(slots));
    let obu = sim::obu_config(&config);
    let float_check = options.float_check;
    let make_pool = Arc::clone(&pool);
    let factory = ProtocolFactory::Custom(Arc::new(move || match make_pool.claim() {
        Some(slot) => Box::new(RemoteObu::new(
            slot,
            Arc::clone(&make_pool),
            obu,
            plan,
            float_check,
        )),
        None => Box::new(Drl::new(obu, &model)),
    }));
    config.validate().map_err(SimError::from)?;
    let world = sim::build_world(&config)?;
    let mut simulation = Simulation::new(&world.map, world.traffic, &config, factory)?;
    let mut ticks = 0;
    for t in 0..config.ticks() {
        if simulation.step()?.is_none() {
            break;
        }
        ticks += 1;
        on_tick(t, &mut processes);
    }
    // The vehicles hand their OBUs back.
    drop(simulation);
    let obus = pool.finish();
    stop_bus_obus.store(true, Ordering::SeqCst);
    for t in bus_obus {
        // Its counters reached the report over the bus already (a thread that could not start
        // ended the run with an error before this).
        let _ = t.join();
    }
    Ok(HilReport {
        ticks,
        obus,
        random_weights: options.config.model.is_none(),
    })
}

/// OBU `i`'s identifiers: host → OBU `0x700 + 2i`, OBU → host `0x701 + 2i` (11-bit).
fn can_ids(i: usize) -> Result<(Id, Id), HilError> {
    let id = |v: usize| {
        u16::try_from(v)
            .ok()
            .and_then(StandardId::new)
            .map(Id::Standard)
    };
    match (id(0x700 + 2 * i), id(0x701 + 2 * i)) {
        (Some(a), Some(b)) => Ok((a, b)),
        _ => Err(HilError::Transport(
            "can: at most 127 OBUs fit the identifiers 0x700..=0x7FF",
        )),
    }
}

/// A `civs-obu --can IFACE` process and the host's SocketCAN link to it.
#[cfg(target_os = "linux")]
fn socketcan_obu(
    options: &HilOptions,
    name: &str,
    i: usize,
    model: &Path,
    extra: &[String],
    format: CanFormat,
) -> Result<(ObuProcess, Box<dyn Link>), HilError> {
    use socketcan::Socket;
    let iface = &options.can_iface;
    let mut transport = vec![
        "--can".to_string(),
        iface.clone(),
        "--can-rx".into(),
        format!("{:#x}", 0x700 + 2 * i),
        "--can-tx".into(),
        format!("{:#x}", 0x701 + 2 * i),
    ];
    if format == CanFormat::Fd {
        transport.push("--fd".into());
    }
    let p = ObuProcess::spawn_on(&options.obu_binary, &[], name, model, &transport, extra)?;
    let (to_obu, from_obu) = can_ids(i)?;
    let place = format!("{iface} ids {:#x}/{:#x}", 0x700 + 2 * i, 0x701 + 2 * i);
    let open_error = |source| HilError::Io {
        what: format!("cannot open CAN interface {iface} for {name}"),
        source,
    };
    let link: Box<dyn Link> = if format == CanFormat::Fd {
        let s = socketcan::CanFdSocket::open(iface).map_err(open_error)?;
        s.set_read_timeout(options.timeout).map_err(open_error)?;
        Box::new(CanObuLink::new(name, &place, s, format, to_obu, from_obu))
    } else {
        let s = socketcan::CanSocket::open(iface).map_err(open_error)?;
        s.set_read_timeout(options.timeout).map_err(open_error)?;
        Box::new(CanObuLink::new(name, &place, s, format, to_obu, from_obu))
    };
    Ok((p, link))
}

#[cfg(not(target_os = "linux"))]
fn socketcan_obu(
    _: &HilOptions,
    _: &str,
    _: usize,
    _: &Path,
    _: &[String],
    _: CanFormat,
) -> Result<(ObuProcess, Box<dyn Link>), HilError> {
    Err(HilError::Transport(
        "can: SocketCAN exists on Linux only; use --can-iface mem",
    ))
}

/// `civs hil`: run, print the report; an error when any decision mismatched or an OBU was lost.
pub fn main(args: &HilArgs) -> anyhow::Result<()> {
    let mut run = args.run.clone();
    run.protocol = Some(ProtocolKind::Drl);
    // `resolve` insists on a model for drl: check the rest with a stand-in path.
    let model = run.model.clone();
    if model.is_none() {
        run.model = Some(PathBuf::from("(random weights)"));
    }
    let mut config = run.resolve()?;
    config.model = model;
    let options = HilOptions {
        config,
        obus: args.obus,
        connect: args.connect.clone(),
        transport: args.transport,
        can_iface: args.can_iface.clone(),
        can_fd: args.fd,
        faults: args.faults,
        timeout: Duration::from_millis(args.timeout_ms),
        obu_binary: args
            .obu_bin
            .clone()
            .unwrap_or_else(civs_hil::default_obu_binary),
        float_check: args.float_check,
    };
    let c = &options.config;
    eprintln!(
        "civs hil: {}, {} vehicles, {} s; {} OBUs started here over {} + {} connected over udp; faults: {}{}",
        c.map,
        c.vehicles,
        c.duration,
        options.obus,
        match (options.transport, options.can_iface.as_str(), options.can_fd) {
            (Transport::Udp, _, _) => "udp".to_string(),
            (Transport::Can, "mem", fd) => format!("{} on in-memory buses (sessions on threads)", if fd { "CAN FD" } else { "CAN" }),
            (Transport::Can, iface, fd) => format!("{} on {iface}", if fd { "CAN FD" } else { "CAN" }),
        },
        options.connect.len(),
        if options.faults.any() {
            options.faults.to_string()
        } else {
            "none".into()
        },
        if c.model.is_none() {
            "; RANDOM weights (plumbing only: pass --model for a trained blob)"
        } else {
            ""
        }
    );
    let started = std::time::Instant::now();
    let report = run_with_binary_check(&options)?;
    print!("{}", report.describe());
    eprintln!(
        "civs hil: {} ticks in {:.1} s wall",
        report.ticks,
        started.elapsed().as_secs_f64()
    );
    let (mismatches, lost) = (report.mismatches(), report.lost());
    if mismatches > 0 {
        anyhow::bail!("{mismatches} remote replies differ from the in-process firmware");
    }
    if !lost.is_empty() {
        anyhow::bail!("OBUs lost during the run: {}", lost.join(", "));
    }
    Ok(())
}

fn run_with_binary_check(options: &HilOptions) -> anyhow::Result<HilReport> {
    let spawns = options.transport == Transport::Udp || options.can_iface != "mem";
    if options.obus > 0 && spawns && !Path::new(&options.obu_binary).exists() {
        anyhow::bail!(
            "no civs-obu at {}: build it (`cargo build --release -p civs-hil`) or pass --obu-bin",
            options.obu_binary.display()
        );
    }
    Ok(run(options, &mut |_, _| {})?)
}

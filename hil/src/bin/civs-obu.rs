//! `civs-obu`: the OBU firmware's session as a process. The std shim only moves bytes: UDP
//! datagrams (one frame each) in and out; ticks come in the host's messages.
//!
//! Prints `civs-obu ready udp ADDR` once bound (so `--udp 127.0.0.1:0` can pick a free port).

use std::io::Write;
use std::net::UdpSocket;
use std::path::PathBuf;

use anyhow::Context;
use civs_firmware::config::ObuConfig;
use civs_firmware::obu::Session;
use civs_firmware::policy::Decision;
use civs_hil::process::READY_PREFIX;
use clap::Parser;

/// The CIVS OBU: decides each tick whether to Transmit or Discard the CPM, with the firmware's
/// int8 Q-network, for a host that sends it the tick's inputs (`firmware/src/wire/FORMAT.md`).
#[derive(Debug, Parser)]
#[command(name = "civs-obu", version, about)]
struct Args {
    /// Model blob (`civs-model random-blob` writes one for bring-up).
    #[arg(long, value_name = "FILE")]
    model: PathBuf,
    /// Serve over UDP on this address (`127.0.0.1:0`: any free port), one frame per datagram.
    #[arg(long, value_name = "ADDR")]
    udp: Option<String>,
    /// Serve over SocketCAN on this interface (ISO-TP; classic 8-byte CAN, or 64-byte CAN FD
    /// with --fd). Needs a kernel with AF_CAN (`ip link add vcan0 type vcan`).
    #[arg(long, value_name = "IFACE", conflicts_with = "udp")]
    can: Option<String>,
    /// With --can: CAN FD frames of 64 bytes instead of classic 8-byte CAN.
    #[arg(long, requires = "can")]
    fd: bool,
    /// With --can: the identifier the host sends on (11-bit, hex accepted as 0x…).
    #[arg(long, value_name = "ID", default_value = "0x7A0", value_parser = parse_id)]
    can_rx: u16,
    /// With --can: the identifier the OBU answers on.
    #[arg(long, value_name = "ID", default_value = "0x7A8", value_parser = parse_id)]
    can_tx: u16,
    /// Name in messages.
    #[arg(long, default_value = "civs-obu")]
    name: String,
    /// Also run the f32 path each tick and report its Q-values (the blob needs float weights).
    #[arg(long)]
    float_check: bool,
    /// With --udp: poll the socket without blocking for this many microseconds before sleeping
    /// on it (0: sleep at once). Catches a tick's datagrams and the host's next tick awake.
    #[arg(long, value_name = "US", default_value_t = civs_hil::udp::DEFAULT_SPIN.as_micros() as u64)]
    spin_us: u64,
    /// Exit when standard input closes (the parent that started it has gone).
    #[arg(long)]
    exit_with_parent: bool,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let blob = civs_model::blob_file::read_blob_file(&args.model)
        .with_context(|| format!("{}: no model blob", args.name))?;
    let mut decision = Decision::from_blob(ObuConfig::PAPER, &blob)
        .with_context(|| format!("{}: model blob {} refused", args.name, args.model.display()))?;
    decision.set_float_check(args.float_check);
    // Boxed: the inbox holds up to 64 CPMs of 64 objects (about 150 kB).
    let mut session: Box<Session<'_>> = Box::new(Session::new(decision));
    if args.exit_with_parent {
        std::thread::spawn(|| {
            let _ = std::io::copy(&mut std::io::stdin(), &mut std::io::sink());
            std::process::exit(0);
        });
    }
    if let Some(iface) = &args.can {
        return serve_can(&args, iface, &mut session);
    }
    let Some(bind) = &args.udp else {
        anyhow::bail!("{}: give a transport: --udp ADDR or --can IFACE", args.name);
    };
    let socket =
        UdpSocket::bind(bind).with_context(|| format!("{}: cannot bind UDP {bind}", args.name))?;
    // Best effort: several ticks in flight of small datagrams overflow Linux's default.
    let _ = civs_hil::udp::set_recv_buffer(&socket, civs_hil::udp::RECV_BUFFER);
    let local = socket.local_addr()?;
    let mut stdout = std::io::stdout();
    writeln!(stdout, "{READY_PREFIX}{local}")?;
    stdout.flush()?;
    let options = civs_hil::udp::ServeOptions {
        spin: std::time::Duration::from_micros(args.spin_us),
    };
    civs_hil::udp::serve_with(&socket, &mut session, None, options)
        .with_context(|| format!("{}: serving UDP {local}", args.name))?;
    Ok(())
}

fn parse_id(text: &str) -> Result<u16, String> {
    let t = text.trim();
    let value = match t.strip_prefix("0x").or_else(|| t.strip_prefix("0X")) {
        Some(hex) => u16::from_str_radix(hex, 16),
        None => t.parse::<u16>(),
    }
    .map_err(|e| format!("`{text}` is not a CAN identifier: {e}"))?;
    if value > 0x7FF {
        return Err(format!("{text} is beyond the 11-bit identifiers (0x7FF)"));
    }
    Ok(value)
}

#[cfg(target_os = "linux")]
fn serve_can(args: &Args, iface: &str, session: &mut Session<'_>) -> anyhow::Result<()> {
    use civs_firmware::obu::can::{CanLink, CanLinkError};
    use civs_firmware::wire::isotp::CanFormat;
    use embedded_can::{Id, StandardId};
    use socketcan::Socket;

    let id = |v: u16| StandardId::new(v).map(Id::Standard);
    let (Some(rx), Some(tx)) = (id(args.can_rx), id(args.can_tx)) else {
        anyhow::bail!("{}: CAN identifiers must be 11-bit", args.name);
    };
    let mut delay = |us: u32| std::thread::sleep(std::time::Duration::from_micros(u64::from(us)));
    let name = &args.name;
    let ready = |kind: &str| -> anyhow::Result<()> {
        let mut stdout = std::io::stdout();
        writeln!(stdout, "civs-obu ready {kind} {iface}")?;
        stdout.flush()?;
        Ok(())
    };
    macro_rules! serve {
        ($socket:expr, $format:expr, $kind:expr) => {{
            let mut socket = $socket.with_context(|| {
                format!("{name}: cannot open CAN interface {iface} (does this kernel have AF_CAN?)")
            })?;
            let mut link = CanLink::new($format, rx, tx);
            ready($kind)?;
            loop {
                match link.poll(session, &mut socket, &mut delay) {
                    Ok(()) => {}
                    Err(CanLinkError::Bus(socketcan::Error::Io(e))) => {
                        return Err(anyhow::Error::new(e).context(format!("{name}: CAN {iface}")));
                    }
                    // Error frames, refused flow control: reported, and the OBU goes on.
                    Err(e) => eprintln!("{name}: CAN {iface}: {e}"),
                }
            }
        }};
    }
    if args.fd {
        serve!(socketcan::CanFdSocket::open(iface), CanFormat::Fd, "can-fd")
    } else {
        serve!(socketcan::CanSocket::open(iface), CanFormat::Classic, "can")
    }
}

#[cfg(not(target_os = "linux"))]
fn serve_can(args: &Args, iface: &str, _: &mut Session<'_>) -> anyhow::Result<()> {
    anyhow::bail!(
        "{}: --can {iface}: SocketCAN exists on Linux only",
        args.name
    )
}

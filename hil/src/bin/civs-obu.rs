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
    /// Serve over SocketCAN on this interface (ISO-TP over CAN FD). Needs a kernel with AF_CAN.
    #[arg(long, value_name = "IFACE", conflicts_with = "udp")]
    can: Option<String>,
    /// Name in messages.
    #[arg(long, default_value = "civs-obu")]
    name: String,
    /// Also run the f32 path each tick and report its Q-values (the blob needs float weights).
    #[arg(long)]
    float_check: bool,
    /// Exit when standard input closes (the parent that started it has gone).
    #[arg(long)]
    exit_with_parent: bool,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let blob = std::fs::read(&args.model).with_context(|| {
        format!(
            "{}: cannot read model blob {}",
            args.name,
            args.model.display()
        )
    })?;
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
        anyhow::bail!(
            "{}: --can {iface}: the SocketCAN transport is not built into this civs-obu yet",
            args.name
        );
    }
    let Some(bind) = &args.udp else {
        anyhow::bail!("{}: give a transport: --udp ADDR or --can IFACE", args.name);
    };
    let socket =
        UdpSocket::bind(bind).with_context(|| format!("{}: cannot bind UDP {bind}", args.name))?;
    let local = socket.local_addr()?;
    let mut stdout = std::io::stdout();
    writeln!(stdout, "{READY_PREFIX}{local}")?;
    stdout.flush()?;
    civs_hil::udp::serve(&socket, &mut session, None)
        .with_context(|| format!("{}: serving UDP {local}", args.name))?;
    Ok(())
}

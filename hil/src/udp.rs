//! The OBU's UDP shim: one frame per datagram in, the session's replies one per datagram out,
//! to whoever sent the datagram. It moves bytes and nothing else.

use std::io;
use std::net::UdpSocket;

use civs_firmware::config::MAX_FRAME;
use civs_firmware::obu::Session;
use civs_firmware::wire::{self, WireMessage};

/// Why the shim stopped.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The socket failed.
    #[error("UDP socket failed: {0}")]
    Io(#[from] io::Error),
    /// A reply could not be framed (a firmware bug).
    #[error("a reply could not be framed: {0}")]
    Encode(#[from] wire::EncodeError),
}

/// Serve `session` on `socket` until the socket fails; `datagrams` stops after that many
/// received datagrams when given (tests), and then returns how many were received.
pub fn serve(
    socket: &UdpSocket,
    session: &mut Session<'_>,
    datagrams: Option<u64>,
) -> Result<u64, ServeError> {
    // One byte more than the largest frame: a longer datagram is cut, and rejected as such.
    let mut buf = vec![0u8; MAX_FRAME + 1];
    let mut out = vec![0u8; MAX_FRAME];
    let mut received = 0u64;
    while datagrams.is_none_or(|n| received < n) {
        let (n, peer) = match socket.recv_from(&mut buf) {
            Ok(got) => got,
            // A reply to a host that went away comes back as ICMP "port unreachable" on Linux.
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => continue,
            Err(e) => return Err(e.into()),
        };
        received += 1;
        let mut emit = |m: &WireMessage| -> Result<(), ServeError> {
            let len = wire::encode(m, &mut out)?;
            match socket.send_to(out.get(..len).unwrap_or(&[]), peer) {
                Ok(_) => Ok(()),
                Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => Ok(()),
                Err(e) => Err(e.into()),
            }
        };
        session.on_datagram(buf.get(..n).unwrap_or(&[]), &mut emit)?;
    }
    Ok(received)
}

//! Failures around SUMO: not installed, hung, or answering nonsense. The hung and nonsense
//! servers are small Python stand-ins for `sumo` that speak (or refuse to speak) TraCI.

use std::path::Path;
use std::time::Duration;

use civs_sim::sumo::install::{find_sumo_in, SumoSearch};
use civs_sim::sumo::{SumoInstall, SumoOptions, TraciTraffic};
use civs_sim::world::TrafficSource;

#[test]
fn without_sumo_the_error_says_how_to_install_it() {
    let empty = tempfile::tempdir().unwrap();
    let search = SumoSearch {
        sumo_home: Some(empty.path().as_os_str().to_owned()),
        path: Some(empty.path().as_os_str().to_owned()),
    };
    let err = find_sumo_in(&search).unwrap_err().to_string();
    assert!(err.starts_with("SUMO not found"), "{err}");
    assert!(err.contains("(no bin/sumo)"), "{err}");
    assert!(err.contains("pip install eclipse-sumo==1.28.0"), "{err}");
    assert!(err.contains("SUMO_HOME"), "{err}");
}

#[test]
fn sumo_home_wins_over_path() {
    let home = tempfile::tempdir().unwrap();
    std::fs::create_dir(home.path().join("bin")).unwrap();
    std::fs::write(home.path().join("bin").join("sumo"), "").unwrap();
    let search = SumoSearch {
        sumo_home: Some(home.path().as_os_str().to_owned()),
        path: None,
    };
    let install = find_sumo_in(&search).unwrap();
    assert_eq!(install.sumo, home.path().join("bin").join("sumo"));
    assert_eq!(install.home.as_deref(), Some(home.path()));
}

/// A `sumo` stand-in: reads `--remote-port`, listens there and runs `server` (Python, with the
/// accepted socket as `c`).
fn fake_sumo(dir: &Path, server: &str) -> SumoInstall {
    let script = dir.join("sumo");
    let text = format!(
        "#!/bin/sh\nwhile [ $# -gt 0 ]; do [ \"$1\" = \"--remote-port\" ] && PORT=$2; shift; done\nexec python3 -c '\nimport socket, sys, time\ns = socket.socket()\ns.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)\ns.bind((\"127.0.0.1\", int(sys.argv[1])))\ns.listen(1)\nc, _ = s.accept()\n{server}\n' \"$PORT\"\n"
    );
    std::fs::write(&script, text).unwrap();
    let status = std::process::Command::new("chmod")
        .arg("+x")
        .arg(&script)
        .status()
        .unwrap();
    assert!(status.success());
    SumoInstall {
        sumo: script,
        home: None,
    }
}

fn options(dir: &Path, install: SumoInstall) -> SumoOptions {
    // The stand-in reads neither file, but launch checks that they exist.
    let (net, routes) = (dir.join("unused.net.xml"), dir.join("unused.rou.xml"));
    // We read the first edge's id (to subscribe around it).
    std::fs::write(&net, "<net><edge id=\"e\"/></net>\n").unwrap();
    std::fs::write(&routes, "").unwrap();
    let mut opts = SumoOptions::new(net);
    opts.routes = vec![routes];
    opts.install = Some(install);
    opts.reply_timeout = Duration::from_secs(1);
    opts
}

#[test]
fn a_hung_sumo_is_a_timeout_naming_the_command() {
    let dir = tempfile::tempdir().unwrap();
    let install = fake_sumo(dir.path(), "c.recv(100)\ntime.sleep(30)");
    let err = TraciTraffic::launch(&options(dir.path(), install))
        .err()
        .expect("no reply must fail")
        .to_string();
    assert_eq!(
        err,
        "SUMO sent no reply to getVersion (0x00) within 1.0 s (hung?)"
    );
}

#[test]
fn a_malformed_reply_names_the_command_and_byte() {
    let dir = tempfile::tempdir().unwrap();
    // Reply to getVersion with a status for command 0x05: [len 4 + 7 = 11][cmd len 7][0x05][OK][""].
    let reply = r#"c.recv(100)
c.sendall(bytes([0, 0, 0, 11, 7, 5, 0, 0, 0, 0, 0]))
time.sleep(30)"#;
    let install = fake_sumo(dir.path(), reply);
    let err = TraciTraffic::launch(&options(dir.path(), install))
        .err()
        .expect("a bad reply must fail")
        .to_string();
    assert_eq!(err, "malformed TraCI reply to getVersion (0x00) at byte 1: status is for command 0x05, expected 0x00");
}

#[test]
fn a_reply_length_beyond_any_real_reply_is_malformed_not_an_allocation() {
    let dir = tempfile::tempdir().unwrap();
    // A length field of 0xFFFFFFF0: four gibibytes that must not be allocated.
    let reply = r#"c.recv(100)
c.sendall(bytes([0xFF, 0xFF, 0xFF, 0xF0, 7, 0, 0, 0, 0, 0, 0]))
time.sleep(30)"#;
    let install = fake_sumo(dir.path(), reply);
    let err = TraciTraffic::launch(&options(dir.path(), install))
        .err()
        .expect("an absurd length must fail")
        .to_string();
    assert!(
        err.contains("malformed TraCI reply to getVersion (0x00)"),
        "{err}"
    );
    assert!(
        err.contains("reply length 4294967280 > 67108864 bytes"),
        "{err}"
    );
}

/// A stand-in that speaks TraCI well (no single quotes in it: the script quotes it with them) for the handshake and `good` steps (no road users), then
/// does `then` (Python, with `c` the socket and `recv()` reading one message).
fn fake_sumo_mid_run(dir: &Path, good: usize, then: &str) -> SumoInstall {
    let server = format!(
        r#"import struct
def recv():
    n = struct.unpack(">i", c.recv(4, socket.MSG_WAITALL))[0]
    return c.recv(n - 4, socket.MSG_WAITALL)
def status(cmd):
    return bytes([7, cmd, 0, 0, 0, 0, 0])
def send(body):
    c.sendall(struct.pack(">i", len(body) + 4) + body)
recv()
version = b"SUMO fake"
send(status(0) + bytes([19, 0]) + struct.pack(">i", 21) + struct.pack(">i", len(version)) + version)
recv()
def context(domain, n):
    return status(0x8a) + bytes([13, 0x9a, 0, 0, 0, 1]) + b"e" + bytes([domain, n, 0, 0, 0, 0])
send(context(0xa4, 4) + context(0xae, 3))
for k in range({good}):
    recv()
    send(status(2) + struct.pack(">i", 0))
recv()
{then}"#
    );
    fake_sumo(dir, &server)
}

/// Launch `install` with SUMO `ahead` ticks ahead, take the good ticks, and return the error of
/// the first bad one and the tick it came at.
fn first_error(dir: &Path, install: SumoInstall, ahead: usize) -> (usize, String) {
    let mut opts = options(dir, install);
    opts.ahead = ahead;
    let mut traci = TraciTraffic::launch(&opts).expect("the handshake is good");
    for tick in 0..100 {
        if let Err(e) = traci.step(0.1) {
            return (tick, e.to_string());
        }
    }
    panic!("no error in 100 ticks");
}

#[test]
fn mid_run_failures_read_the_same_running_ahead_and_in_lock_step() {
    let cases = [
        // Exits, saying why on stderr.
        (
            "sys.stderr.write(\"Error: fake failure\\n\")\nsys.stderr.flush()\nsys.exit(3)",
            "SUMO exited (exit status: 3) during simulationStep (0x02); last lines of its stderr:\nError: fake failure",
        ),
        // Hangs.
        ("time.sleep(30)", "SUMO sent no reply to simulationStep (0x02) within 1.0 s (hung?)"),
        // Garbage: a status for command 0x05.
        (
            "send(status(5) + struct.pack(\">i\", 0))\ntime.sleep(30)",
            "malformed TraCI reply to simulationStep (0x02) at byte 1: status is for command 0x05, expected 0x02",
        ),
    ];
    for (then, want) in cases {
        for ahead in [0, 1, civs_sim::sumo::DEFAULT_AHEAD] {
            let dir = tempfile::tempdir().unwrap();
            let install = fake_sumo_mid_run(dir.path(), 5, then);
            let started = std::time::Instant::now();
            let (tick, err) = first_error(dir.path(), install, ahead);
            assert_eq!((tick, err.as_str()), (5, want), "ahead = {ahead}");
            // Dropped, a hung stand-in is killed: waiting for it is bounded by the reply
            // timeout (1 s) and the close grace (1 s), not its 30 s sleep.
            assert!(
                started.elapsed() < Duration::from_secs(8),
                "ahead = {ahead}: {:?}",
                started.elapsed()
            );
        }
    }
}

#[test]
fn dropping_a_run_ahead_on_a_hung_sumo_does_not_wait_for_it() {
    let dir = tempfile::tempdir().unwrap();
    // Answers two steps, then hangs without reading: the reader thread waits for a reply.
    let install = fake_sumo_mid_run(dir.path(), 2, "time.sleep(30)");
    let mut opts = options(dir.path(), install);
    opts.reply_timeout = Duration::from_secs(20);
    let mut traci = TraciTraffic::launch(&opts).unwrap();
    traci.step(0.1).unwrap();
    let pid = traci.sumo_pid();
    let started = std::time::Instant::now();
    drop(traci);
    assert!(
        started.elapsed() < Duration::from_secs(4),
        "drop took {:?}",
        started.elapsed()
    );
    assert!(
        !Path::new(&format!("/proc/{pid}")).exists(),
        "the stand-in (pid {pid}) was not reaped"
    );
}

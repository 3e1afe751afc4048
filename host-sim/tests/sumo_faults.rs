//! Failures around SUMO: not installed, hung, or answering nonsense. The hung and nonsense
//! servers are small Python stand-ins for `sumo` that speak (or refuse to speak) TraCI.

use std::path::Path;
use std::time::Duration;

use civs_sim::sumo::install::{find_sumo_in, SumoSearch};
use civs_sim::sumo::{SumoInstall, SumoOptions, TraciTraffic};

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
    std::fs::write(&net, "").unwrap();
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

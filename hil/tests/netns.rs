//! One OBU in its own network namespace behind a veth pair, as on a vehicle's Ethernet, and a
//! short host-in-the-loop run against it. Needs root (`ip netns`, veth); skips with the reason
//! when the namespace cannot be made.

mod common;

use std::process::Command;

use civs_hil::ObuProcess;
use common::*;

/// A namespace and the host end of its veth pair, removed when dropped.
struct Namespace {
    name: String,
    host_if: String,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("cannot run ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

impl Namespace {
    /// `10.213.S.1/30` on the host end, `10.213.S.2/30` inside.
    fn create(subnet: u8) -> Result<Namespace, String> {
        let pid = std::process::id();
        let ns = Namespace {
            name: format!("civs-hil-{pid}"),
            host_if: format!("vh{pid}"),
        };
        let obu_if = format!("vo{pid}");
        let (host_addr, obu_addr) = (
            format!("10.213.{subnet}.1/30"),
            format!("10.213.{subnet}.2/30"),
        );
        ip(&["netns", "add", &ns.name])?;
        ip(&[
            "link",
            "add",
            &ns.host_if,
            "type",
            "veth",
            "peer",
            "name",
            &obu_if,
        ])?;
        ip(&["link", "set", &obu_if, "netns", &ns.name])?;
        ip(&["addr", "add", &host_addr, "dev", &ns.host_if])?;
        ip(&["link", "set", &ns.host_if, "up"])?;
        let inside = |args: &[&str]| {
            let mut all = vec!["netns", "exec", &ns.name, "ip"];
            all.extend_from_slice(args);
            ip(&all)
        };
        inside(&["addr", "add", &obu_addr, "dev", &obu_if])?;
        inside(&["link", "set", &obu_if, "up"])?;
        inside(&["link", "set", "lo", "up"])?;
        Ok(ns)
    }
}

impl Drop for Namespace {
    fn drop(&mut self) {
        // Deleting the namespace destroys its veth end, and with it the host end.
        let _ = ip(&["netns", "del", &self.name]);
        let _ = ip(&["link", "del", &self.host_if]);
    }
}

#[test]
fn an_obu_behind_a_veth_pair_in_its_own_namespace_decides_bit_identically() {
    let subnet = (std::process::id() % 250) as u8;
    let ns = match Namespace::create(subnet) {
        Ok(ns) => ns,
        Err(why) => {
            eprintln!("SKIPPED: cannot make a network namespace with a veth pair here: {why}");
            return;
        }
    };
    let blob = civs_model::random_blob(11, 16, true).unwrap();
    let model = std::env::temp_dir().join(format!("civs-netns-{}.blob", std::process::id()));
    std::fs::write(&model, &blob).unwrap();
    let prefix: Vec<String> = ["ip", "netns", "exec", &ns.name]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let bind = format!("10.213.{subnet}.2:0");
    let mut obu =
        ObuProcess::spawn(&obu_binary(), &prefix, "obu-veth", &model, &bind, &[]).unwrap();
    let mut opts = options(0, 6, 20, "");
    opts.connect = vec![obu.addr()];
    opts.config.model = Some(model.clone());
    let report = civs_sim::hil::run(&opts, &mut |_, _| {});
    obu.kill();
    drop(ns);
    let _ = std::fs::remove_file(&model);
    let report = report.unwrap();
    let o = &report.obus[0];
    assert_eq!(o.addr, format!("10.213.{subnet}.2:{}", obu.addr().port()));
    assert_eq!(
        (o.ticks, o.decisions_checked, o.mismatches),
        (20, 20, 0),
        "{}",
        report.describe()
    );
}

//! `--remote`: loop closure with one follower on another host, beside the all-local figure.
//!
//! Two `formation run --host` launchers on this machine (host a: plant, sensor, leader, f1;
//! host b: f2), each with its bridge, Zenoh between them over `quic/127.0.0.1` with mutual TLS
//! (certificates made here with `rcgen`), paper-part3 in realtime; right before it the same
//! scenario all on one host. The plant measures loop closure (publish of tick k → every command
//! of tick k back) in both, so the difference is what the trip through the bridges and Zenoh
//! costs.

use crate::procs::Children;
use crate::real::LatencyBinDir;
use anyhow::Context;
use formation_ipc::latency::{Latency, Percentiles};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// What the remote run measured.
#[derive(Debug)]
pub struct RemoteOutcome {
    /// Loop closure of the two-host run.
    pub remote: Percentiles,
    /// Deadline misses per robot of the two-host run.
    pub misses: serde_json::Value,
    /// The main host bridge's counts.
    pub bridge: serde_json::Value,
}

/// A directory removed when dropped.
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A CA and a certificate per host for 127.0.0.1, in `dir`.
fn certificates(dir: &Path) -> anyhow::Result<()> {
    use rcgen::{BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair};
    let ca_key = KeyPair::generate()?;
    let mut ca = CertificateParams::new(Vec::<String>::new())?;
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.distinguished_name.push(DnType::CommonName, "formation-bench CA");
    std::fs::write(dir.join("ca.pem"), ca.self_signed(&ca_key)?.pem())?;
    let issuer = Issuer::new(ca, ca_key);
    for h in ["a", "b"] {
        let key = KeyPair::generate()?;
        let mut p = CertificateParams::new(vec!["127.0.0.1".to_string()])?;
        p.distinguished_name.push(DnType::CommonName, h);
        p.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        std::fs::write(dir.join(format!("{h}.pem")), p.signed_by(&key, &issuer)?.pem())?;
        std::fs::write(dir.join(format!("{h}.key")), key.serialize_pem())?;
    }
    Ok(())
}

/// paper-part3, realtime, `seconds` long, f2 on host b, host a listening on `port`.
pub fn scenario(seconds: f64, port: u16) -> anyhow::Result<String> {
    let base = formation_core::scenario::embedded("paper-part3").context("paper-part3 is not embedded")?;
    let mut t: toml::Table = base.parse()?;
    t.insert("duration".into(), toml::Value::Float(seconds));
    let mut timing = toml::Table::new();
    timing.insert("mode".into(), "realtime".into());
    t.insert("timing".into(), toml::Value::Table(timing));
    Ok(format!(
        "{}\n[hosts]\nca = \"ca.pem\"\n[hosts.a]\nprocesses = [\"plant\", \"sensor\", \"leader\", \"f1\"]\n\
         listen = [\"quic/127.0.0.1:{port}\"]\ncert = \"a.pem\"\nkey = \"a.key\"\n\
         [hosts.b]\nprocesses = [\"f2\"]\nconnect = [\"quic/127.0.0.1:{port}\"]\ncert = \"b.pem\"\nkey = \"b.key\"\n",
        toml::to_string(&t)?
    ))
}

/// A UDP port that is free on 127.0.0.1 now.
fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::UdpSocket::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// Runs paper-part3 for `seconds` over two hosts on this machine.
pub fn run(bin_dir: &Path, seconds: f64, startup: Duration) -> anyhow::Result<RemoteOutcome> {
    let wrapped = LatencyBinDir::new(bin_dir, 9000)?;
    let dir = Scratch(std::env::temp_dir().join(format!("formation-bench-{}-remote", std::process::id())));
    let _ = std::fs::remove_dir_all(&dir.0);
    std::fs::create_dir_all(&dir.0).with_context(|| format!("creating {}", dir.0.display()))?;
    certificates(&dir.0)?;
    let file = dir.0.join("two-hosts.toml");
    std::fs::write(&file, scenario(seconds, free_port()?)?)?;
    let run_id = format!("bench{}", std::process::id());
    let formation = wrapped.dir.0.join("formation");
    let args = |host: &str| -> Vec<String> {
        let out = dir.0.join(host).display().to_string();
        let timeout = format!("{}", startup.as_secs_f64());
        let file = file.display().to_string();
        ["run", &file, "--host", host, "--run-id", &run_id, "--quiet", "--no-plots", "--out", &out]
            .iter()
            .map(|s| s.to_string())
            .chain(["--startup-timeout".to_string(), timeout])
            .collect()
    };
    let mut children = Children::default();
    // The bridges and processes log every peer that comes and goes at INFO: warnings only here.
    let quiet = [("RUST_LOG", "warn")];
    children.spawn_with_env("host b", &formation, &args("b"), &quiet)?;
    children.spawn_with_env("host a", &formation, &args("a"), &quiet)?;
    let (done, statuses) = children.wait_all_for(Duration::from_secs_f64(seconds + 60.0));
    anyhow::ensure!(done, "the two-host run did not end within {:.0} s", seconds + 60.0);
    crate::procs::check_statuses(&statuses).context("the two-host run")?;
    let read = |p: PathBuf| -> anyhow::Result<serde_json::Value> {
        let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
        serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))
    };
    let summary = read(dir.0.join("a").join("summary.json"))?;
    let bridge = read(dir.0.join("a").join("bridge-a.json"))?;
    let remote = Latency::read(&wrapped.histogram)?.percentiles();
    Ok(RemoteOutcome { remote, misses: summary["timing"]["deadline_misses"].clone(), bridge })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_two_host_scenario_is_valid_and_puts_f2_on_b() {
        let text = super::scenario(5.0, 17000).unwrap();
        let s = formation_core::scenario::Scenario::from_toml(&text, "bench remote", &[]).unwrap();
        let h = s.hosts.unwrap();
        assert_eq!(h.host_of("f2"), Some("b"));
        assert_eq!(h.main_host(), "a");
    }
}

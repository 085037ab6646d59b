//! `[hosts]`: a formation spread over several machines.
//!
//! Each host runs some of the processes and one bridge (`formation-bridge`) that carries the
//! run's services across to the other hosts over Zenoh, TLS with mutual authentication. The
//! host that runs the plant is the *main* host: the obstacle sensor and the recorder
//! (`formation run` itself) are there too. Inside a host everything stays on iceoryx2, in a
//! namespace of its own ([`local_run_id`]), so two hosts never meet in shared memory even when
//! they are network namespaces of one machine.
//!
//! ```toml
//! [hosts]
//! ca = "certs/ca.pem"          # the CA that signed every host's certificate
//! [hosts.a]
//! processes = ["plant", "sensor", "leader", "f1"]
//! listen = ["quic/192.0.2.1:7447"]
//! cert = "certs/a.pem"
//! key = "certs/a.key"
//! [hosts.b]
//! processes = ["f2"]
//! connect = ["quic/192.0.2.1:7447"]
//! cert = "certs/b.pem"
//! key = "certs/b.key"
//! ```

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The `[hosts]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hosts {
    /// PEM file of the certificate authority every host's certificate must be signed by.
    pub ca: PathBuf,
    /// Zenoh multicast scouting (off: only the explicit endpoints are used).
    #[serde(default)]
    pub scouting: bool,
    /// Zenoh link lease (ms): how long a silent link lives before the peer counts as gone.
    #[serde(default = "default_lease_ms")]
    pub lease_ms: u64,
    /// The hosts by name.
    #[serde(flatten)]
    pub hosts: BTreeMap<String, Host>,
}

fn default_lease_ms() -> u64 {
    1000
}

/// One host of `[hosts]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Host {
    /// The processes it runs: `plant`, `sensor`, `leader`, `f1`, `f2`, ….
    pub processes: Vec<String>,
    /// Zenoh endpoints its bridge listens on (`quic/ADDRESS:PORT` or `tls/ADDRESS:PORT`).
    #[serde(default)]
    pub listen: Vec<String>,
    /// Zenoh endpoints its bridge connects to.
    #[serde(default)]
    pub connect: Vec<String>,
    /// PEM certificate of this host (signed by `ca`).
    pub cert: PathBuf,
    /// PEM private key of `cert`.
    pub key: PathBuf,
}

/// The non-robot processes a host can run.
pub const SERVICES: [&str; 2] = ["plant", "sensor"];

impl Hosts {
    /// Checks the section against the scenario's robots; `lockstep` says whether the scenario
    /// runs in lockstep (refused across hosts).
    pub fn validate(&self, robots: &[String], lockstep: bool) -> Result<(), String> {
        if self.hosts.is_empty() {
            return Err("hosts: name at least one host ([hosts.NAME] with processes, cert, key)".into());
        }
        if self.lease_ms < 100 || self.lease_ms > 60_000 {
            return Err(format!("hosts.lease_ms = {}: give 100 to 60000 ms", self.lease_ms));
        }
        let mut owner: BTreeMap<&str, &str> = BTreeMap::new();
        for (name, h) in &self.hosts {
            let ok = !name.is_empty()
                && name.len() <= 16
                && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
            if !ok {
                return Err(format!("hosts.{name}: a host name is 1 to 16 characters from A-Z, a-z, 0-9, '-', '_'"));
            }
            for p in &h.processes {
                if !SERVICES.contains(&p.as_str()) && !robots.contains(p) {
                    return Err(format!(
                        "hosts.{name}.processes: `{p}` is not a process of this scenario (plant, sensor, {})",
                        robots.join(", ")
                    ));
                }
                if let Some(other) = owner.insert(p, name) {
                    return Err(format!("hosts.{name}.processes: `{p}` is already on host `{other}`"));
                }
            }
            for e in h.listen.iter().chain(&h.connect) {
                if !e.starts_with("quic/") && !e.starts_with("tls/") {
                    return Err(format!(
                        "hosts.{name}: endpoint `{e}`: hosts talk over TLS only: `quic/ADDRESS:PORT` (TLS 1.3 \
                         over QUIC, recommended) or `tls/ADDRESS:PORT` (TLS over TCP)"
                    ));
                }
            }
            if self.hosts.len() > 1 && h.listen.is_empty() && h.connect.is_empty() {
                return Err(format!("hosts.{name}: give `listen` or `connect` endpoints (scouting is no substitute)"));
            }
        }
        for p in SERVICES.iter().copied().chain(robots.iter().map(String::as_str)) {
            if !owner.contains_key(p) {
                return Err(format!("hosts: `{p}` is on no host; every process needs one"));
            }
        }
        if owner.get("sensor") != owner.get("plant") {
            return Err("hosts: the sensor must be on the plant's host (it reads the plant's true states)".into());
        }
        if lockstep && self.hosts.len() > 1 {
            return Err("hosts: lockstep across hosts is not supported (every tick would wait on network round \
                        trips of each remote robot and one lost message would stall the formation); use \
                        timing.mode = \"realtime\""
                .into());
        }
        Ok(())
    }

    /// Makes the certificate paths absolute, relative to `dir` (the scenario file's directory).
    pub fn resolve_paths(&mut self, dir: &Path) {
        let fix = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = dir.join(&*p);
            }
        };
        fix(&mut self.ca);
        for h in self.hosts.values_mut() {
            fix(&mut h.cert);
            fix(&mut h.key);
        }
    }

    /// The host that runs `process`.
    pub fn host_of(&self, process: &str) -> Option<&str> {
        self.hosts.iter().find(|(_, h)| h.processes.iter().any(|p| p == process)).map(|(n, _)| n.as_str())
    }

    /// The main host: the plant's.
    pub fn main_host(&self) -> &str {
        self.host_of("plant").unwrap_or_default()
    }

    /// Host `name`, or an error listing the hosts.
    pub fn host(&self, name: &str) -> Result<&Host, String> {
        self.hosts.get(name).ok_or_else(|| {
            format!(
                "no host `{name}` in [hosts] (hosts: {})",
                self.hosts.keys().cloned().collect::<Vec<_>>().join(", ")
            )
        })
    }
}

/// The iceoryx2 namespace of one host of a multi-host run: the run id and the host name, so
/// hosts that share a machine's shared memory (network namespaces, tests) never meet in it.
pub fn local_run_id(run_id: &str, host: &str) -> String {
    format!("{run_id}-{host}")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_hosts() -> Hosts {
        let text = r#"
ca = "ca.pem"
[a]
processes = ["plant", "sensor", "leader", "f1"]
listen = ["quic/192.0.2.1:7447"]
cert = "a.pem"
key = "a.key"
[b]
processes = ["f2"]
connect = ["quic/192.0.2.1:7447"]
cert = "b.pem"
key = "b.key"
"#;
        toml::from_str(text).unwrap()
    }

    fn robots() -> Vec<String> {
        vec!["leader".into(), "f1".into(), "f2".into()]
    }

    #[test]
    fn bad_sections_are_refused_with_the_reason() {
        let check = |f: &dyn Fn(&mut Hosts), lockstep: bool, want: &str| {
            let mut h = two_hosts();
            f(&mut h);
            let e = h.validate(&robots(), lockstep).unwrap_err();
            assert!(e.contains(want), "{e}");
        };
        check(&|_| {}, true, "lockstep across hosts");
        check(&|h| h.hosts.get_mut("b").unwrap().processes.clear(), false, "`f2` is on no host");
        check(&|h| h.hosts.get_mut("b").unwrap().processes.push("f1".into()), false, "already on host `a`");
        check(&|h| h.hosts.get_mut("b").unwrap().processes.push("f9".into()), false, "`f9` is not a process");
        check(&|h| h.hosts.get_mut("b").unwrap().connect = vec!["tcp/192.0.2.1:7447".into()], false, "TLS only");
        let mut h = two_hosts();
        h.hosts.get_mut("b").unwrap().connect = vec!["tls/192.0.2.1:7447".into()];
        assert!(h.validate(&robots(), false).is_ok());
        check(&|h| h.hosts.get_mut("b").unwrap().connect.clear(), false, "give `listen` or `connect`");
        check(
            &|h| {
                h.hosts.get_mut("a").unwrap().processes.retain(|p| p != "sensor");
                h.hosts.get_mut("b").unwrap().processes.push("sensor".into());
            },
            false,
            "sensor must be on the plant's host",
        );
        check(&|h| h.lease_ms = 5, false, "lease_ms");
    }

    #[test]
    fn relative_certificate_paths_follow_the_scenario_file() {
        let mut h = two_hosts();
        h.resolve_paths(Path::new("/etc/formation"));
        assert_eq!(h.ca, PathBuf::from("/etc/formation/ca.pem"));
        assert_eq!(h.hosts["b"].key, PathBuf::from("/etc/formation/b.key"));
        assert_eq!(local_run_id("r1", "b"), "r1-b");
    }
}

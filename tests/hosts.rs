//! A formation over two hosts: two network namespaces joined by a veth pair, with addresses
//! that exist only inside them (no default route: nothing can leave). Host A runs the plant,
//! sensor, leader and f1, host B runs f2; each runs `formation run --host NAME` and its bridge
//! (Zenoh over TLS with mutual authentication, certificates made here with `rcgen`).
//!
//! Needs root (CAP_SYS_ADMIN and CAP_NET_ADMIN) to create namespaces; where that is refused the
//! tests say SKIPPED on stderr and pass.

use crate::util::{Launch, Scratch, exclusive, processes_with, text};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

/// Two network namespaces and the veth pair between them; dropped, they are deleted.
struct TwoHosts {
    a: String,
    b: String,
    addr_a: String,
    addr_b: String,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let o = Command::new("ip").args(args).output().map_err(|e| format!("ip: {e}"))?;
    if o.status.success() {
        Ok(())
    } else {
        Err(format!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&o.stderr).trim()))
    }
}

impl TwoHosts {
    /// Creates them, or says why not (the caller skips).
    fn create(tag: u8) -> Result<Self, String> {
        let id = std::process::id() % 100_000;
        let h = TwoHosts {
            a: format!("fm{id}{tag}a"),
            b: format!("fm{id}{tag}b"),
            addr_a: format!("10.213.{tag}.1"),
            addr_b: format!("10.213.{tag}.2"),
        };
        ip(&["netns", "add", &h.a])?;
        let (va, vb) = (format!("fv{id}{tag}a"), format!("fv{id}{tag}b"));
        let setup = || -> Result<(), String> {
            ip(&["netns", "add", &h.b])?;
            ip(&["link", "add", &va, "netns", &h.a, "type", "veth", "peer", "name", &vb, "netns", &h.b])?;
            for (ns, dev, addr) in [(&h.a, &va, &h.addr_a), (&h.b, &vb, &h.addr_b)] {
                ip(&["-n", ns, "addr", "add", &format!("{addr}/30"), "dev", dev])?;
                ip(&["-n", ns, "link", "set", dev, "up"])?;
                ip(&["-n", ns, "link", "set", "lo", "up"])?;
            }
            Ok(())
        };
        setup()?;
        Ok(h)
    }

    /// Packets received on the veth end inside `ns`.
    fn veth_rx_packets(&self, ns: &str) -> u64 {
        let o = Command::new("ip").args(["-n", ns, "-s", "-j", "link", "show", "type", "veth"]).output().unwrap();
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap_or_default();
        v[0]["stats64"]["rx"]["packets"].as_u64().unwrap_or(0)
    }

    /// [`TwoHosts::create`], or `None` after saying on stderr that `test` is skipped.
    fn create_or_skip(tag: u8, test: &str) -> Option<Self> {
        Self::create(tag).map_err(|e| eprintln!("SKIPPED {test}: cannot make network namespaces here ({e})")).ok()
    }

    /// `formation run ARGS` inside namespace `ns`.
    fn launch(&self, ns: &str, args: &[&str], out: &Path) -> Launch {
        let formation = crate::util::bin("formation");
        let mut prefix = vec!["ip", "netns", "exec", ns];
        let f = formation.display().to_string();
        prefix.push(&f);
        Launch::start_with(&prefix, args, out)
    }

    /// The TCP and UDP sockets inside `ns` (`ss`), as text.
    fn sockets(&self, ns: &str) -> String {
        Command::new("ip")
            .args(["netns", "exec", ns, "ss", "-Hantu"])
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
            .unwrap_or_default()
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        // Deleting a namespace deletes its end of the veth pair, and so the pair.
        let _ = ip(&["netns", "del", &self.a]);
        let _ = ip(&["netns", "del", &self.b]);
    }
}

/// A CA, a certificate and key per host signed by it (with the host's address as its name),
/// and a rogue CA's certificate for host b.
fn certificates(dir: &Path, addr_a: &str, addr_b: &str) {
    use rcgen::{BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair};
    let ca = |name: &str| {
        let key = KeyPair::generate().unwrap();
        let mut p = CertificateParams::new(Vec::<String>::new()).unwrap();
        p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        p.distinguished_name.push(DnType::CommonName, name);
        let cert = p.self_signed(&key).unwrap();
        (cert, Issuer::new(p, key))
    };
    let host = |issuer: &Issuer<'_, KeyPair>, addr: &str, file: &str| {
        let key = KeyPair::generate().unwrap();
        let mut p = CertificateParams::new(vec![addr.to_string()]).unwrap();
        p.distinguished_name.push(DnType::CommonName, file);
        p.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        let cert = p.signed_by(&key, issuer).unwrap();
        std::fs::write(dir.join(format!("{file}.pem")), cert.pem()).unwrap();
        std::fs::write(dir.join(format!("{file}.key")), key.serialize_pem()).unwrap();
    };
    let (ca_cert, issuer) = ca("formation test CA");
    std::fs::write(dir.join("ca.pem"), ca_cert.pem()).unwrap();
    host(&issuer, addr_a, "a");
    host(&issuer, addr_b, "b");
    let (_, rogue) = ca("somebody else's CA");
    host(&rogue, addr_b, "rogue-b");
}

/// paper-part1 in realtime for `duration` s with f2 on host b; `b_cert` names b's certificate.
fn scenario(dir: &Path, h: &TwoHosts, duration: f64, b_cert: &str, supervision: &str) -> String {
    let base = formation_core::scenario::embedded("paper-part1").unwrap();
    let mut t: toml::Table = base.parse().unwrap();
    t.insert("duration".into(), toml::Value::Float(duration));
    t.insert("timing".into(), toml::Value::Table(toml::toml! { mode = "realtime" }));
    let text = format!(
        "{}\n{supervision}\n[hosts]\nca = \"ca.pem\"\nlease_ms = 1000\n\
         [hosts.a]\nprocesses = [\"plant\", \"sensor\", \"leader\", \"f1\"]\nlisten = [\"quic/{a}:7447\"]\n\
         cert = \"a.pem\"\nkey = \"a.key\"\n\
         [hosts.b]\nprocesses = [\"f2\"]\nconnect = [\"quic/{a}:7447\"]\ncert = \"{b_cert}.pem\"\nkey = \"{b_cert}.key\"\n",
        toml::to_string(&t).unwrap(),
        a = h.addr_a,
    );
    let path = dir.join(format!("two-hosts-{b_cert}.toml"));
    std::fs::write(&path, text).unwrap();
    path.display().to_string()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

/// Everything of run `id` is gone: processes and both hosts' iceoryx2 files.
fn assert_clean(id: &str) {
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    while !processes_with(id).is_empty() && std::time::Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(processes_with(id).is_empty(), "processes of run {id} still alive");
    for host in ["a", "b"] {
        let local = formation_core::hosts::local_run_id(id, host);
        assert!(formation_ipc::transport::namespace_files(&local).is_empty(), "files of {local} left behind");
    }
}

#[test]
fn a_formation_over_two_hosts_survives_losing_the_remote_bridge() {
    let _x = exclusive();
    let Some(hosts) = TwoHosts::create_or_skip(1, "a_formation_over_two_hosts") else { return };
    let dir = Scratch::new("two-hosts");
    certificates(dir.path(), &hosts.addr_a, &hosts.addr_b);
    // f2's bridge is SIGKILLed 5 s into host b's run; host b's launcher restarts it.
    let sup = "[supervision]\nrestart = \"on-failure\"\nbackoff_ms = 300\ninject = [\"kill:bridge-b@5s\"]";
    let file = scenario(dir.path(), &hosts, 16.0, "b", sup);
    let id = format!("hosts{}", std::process::id());
    let (out_a, out_b) = (dir.path().join("a"), dir.path().join("b"));
    let common = ["--run-id", &id, "--no-plots", "--quiet", "--startup-timeout", "20"];
    let mut b = hosts.launch(&hosts.b, &[&[file.as_str(), "--host", "b"][..], &common[..]].concat(), &out_b);
    let mut a = hosts.launch(&hosts.a, &[&[file.as_str(), "--host", "a"][..], &common[..]].concat(), &out_a);

    // The hosts talk over the namespaces' own addresses (host a listens on its own, the veth
    // pair carries the traffic) and nothing of it shows in the machine's own namespace.
    let listening = format!("{}:7447", hosts.addr_a);
    let up = a.wait_for(Duration::from_secs(20), |_| hosts.sockets(&hosts.a).contains(&listening));
    assert!(up, "host a does not listen on {listening}: {}", hosts.sockets(&hosts.a));
    let own = Command::new("ss").args(["-Hantu"]).output().unwrap();
    assert!(!String::from_utf8_lossy(&own.stdout).contains(":7447"), "a socket on port 7447 outside the namespaces");

    // `formation top` on host a's namespace shows where each process runs, and host a's bridge.
    let local = formation_core::hosts::local_run_id(&id, "a");
    let o = crate::util::formation(&["top", &local, "--once", "1", "--scenario", &file]);
    assert!(o.status.success(), "{}", text(&o));
    let screen = String::from_utf8_lossy(&o.stdout);
    for want in ["hosts: a [plant sensor leader f1]: bridge up here", "b [f2]: "] {
        assert!(screen.contains(want), "`{want}` missing from\n{screen}");
    }

    let oa = a.wait(Duration::from_secs(60)).clone();
    assert!(oa.status.success(), "host a failed:\n{}", text(&oa));
    let ob = b.wait(Duration::from_secs(20)).clone();
    assert!(ob.status.success(), "host b failed:\n{}", text(&ob));

    // Both ends of the pair carried the run (100 Hz each way for 16 s).
    for ns in [&hosts.a, &hosts.b] {
        let rx = hosts.veth_rx_packets(ns);
        assert!(rx > 1000, "{ns} received {rx} packets on its veth");
    }
    let summary = json(&out_a.join("summary.json"));
    let timing = &summary["timing"];
    // f2 was braked while its bridge was gone, and came back to its slot.
    let lost = timing["lost_ticks"]["f2"].as_u64().unwrap();
    assert!(lost >= 3, "f2 was never counted lost: {timing}");
    assert!(lost < 600, "f2 was lost for {lost} ticks: {timing}");
    // f1 lives with the plant: it is never lost, unless this machine is too loaded to hold
    // the realtime deadlines at all (the plant itself woke up late), as the fault tests allow.
    if timing["wakeup_latency_us"]["p99"].as_f64().unwrap_or(0.0) < 2000.0 {
        assert_eq!(timing["lost_ticks"]["f1"].as_u64(), Some(0), "{timing}");
    }
    // Back in its slot after the outage: a whole second (100 ticks) within 5 cm of it. (Not
    // just the final tick: a loaded machine makes a remote robot miss the odd deadline.) On a
    // machine too loaded to hold the deadlines of the robots beside the plant (f1 missed more
    // than 1 % of them: the plant itself wakes milliseconds late), the remote robot, behind
    // two debug-built bridges, misses three in a row again and again and is braked each time:
    // then what is checked is that it is back in the run after the outage (its commands reach
    // the plant again and it is not lost at the end).
    let ticks = timing["ticks"].as_u64().unwrap();
    let held = timing["deadline_misses"]["f1"].as_u64().unwrap_or(0) * 100 <= ticks;
    let f2 = &summary["robots"]["f2"];
    if held {
        let csv = std::fs::read_to_string(out_a.join("trajectory.csv")).unwrap();
        let deviation: Vec<(f64, f64)> = csv
            .lines()
            .skip(1)
            .filter(|l| l.split(',').nth(1) == Some("f2"))
            .map(|l| {
                let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect();
                (f[0], (f[2] - f[8]).hypot(f[3] - f[9]))
            })
            .collect();
        let back = deviation.windows(100).any(|w| w[0].0 > 7.0 && w.iter().all(|(_, d)| *d < 0.05));
        assert!(back, "f2 did not get back to its slot after the outage: {f2}\n{timing}");
    } else {
        let plant_log = std::fs::read_to_string(out_a.join("logs").join("plant.log")).unwrap_or_default();
        let changes: Vec<(bool, u64)> = plant_log
            .lines()
            .filter_map(|l| {
                let back = l.contains("f2 is back at tick ");
                let lost = l.contains("f2 lost at tick ");
                let tick = l.split("at tick ").nth(1)?.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok()?;
                (back || lost).then_some((back, tick))
            })
            .collect();
        let back_after = changes.iter().any(|&(back, _)| back);
        let lost_at_end = changes.last().is_some_and(|&(back, _)| !back);
        assert!(back_after && !lost_at_end, "f2 not back in the run after the outage: {changes:?}\n{timing}");
        eprintln!(
            "machine too loaded for the 5 cm check (f1 missed {} of {ticks} deadlines): {f2}",
            timing["deadline_misses"]["f1"]
        );
    }
    let bridge_log = std::fs::read_to_string(out_a.join("logs").join("bridge-a.log")).unwrap();
    assert!(bridge_log.contains("bridge of host b vanished"), "{bridge_log}");
    let host_b = json(&out_b.join("host-summary.json"));
    let b_log = std::fs::read_to_string(out_b.join("logs").join("bridge-b.log")).unwrap_or_default();
    assert_eq!(bridge_log.matches("bridge of host b joined").count(), 2, "{bridge_log}\n{host_b}\n{b_log}");
    let kinds: Vec<String> =
        host_b["faults"].as_array().unwrap().iter().map(|f| format!("{} {}", f["kind"], f["process"])).collect();
    assert!(kinds.iter().any(|k| k.contains("kill") && k.contains("bridge-b")), "{kinds:?}");
    assert!(kinds.iter().any(|k| k.contains("restart") && k.contains("bridge-b")), "{kinds:?}");
    // The bridges checked everything and dropped nothing of this clean run. They carried f2's
    // commands before and after the outage: over 1000 of the 1600 ticks, or, on a machine too
    // loaded to hold the deadlines (above), over a quarter of them (a CI run with the plant's
    // wake-up p99 at 40 ms had f2 answer 814: the remote robot behind two debug-built bridges
    // computes fewer ticks, it does not drop them).
    let stats = json(&out_a.join("bridge-a.json"));
    let least = if held { 1000 } else { ticks / 4 };
    assert!(stats["forwarded_in"]["formation/command/f2"].as_u64().unwrap() > least, "{stats}\n{timing}");
    assert!(stats["dropped"].as_object().unwrap().values().all(|v| v.as_u64() == Some(0)), "{stats}");
    drop((a, b));
    assert_clean(&id);
}

#[test]
fn a_bridge_without_a_certificate_of_the_run_cannot_join() {
    let _x = exclusive();
    let Some(hosts) = TwoHosts::create_or_skip(2, "a_bridge_without_a_certificate") else { return };
    let dir = Scratch::new("rogue-host");
    certificates(dir.path(), &hosts.addr_a, &hosts.addr_b);
    // Host b holds a certificate from another CA; host a the run's.
    let good = scenario(dir.path(), &hosts, 5.0, "b", "");
    let rogue = scenario(dir.path(), &hosts, 5.0, "rogue-b", "");
    let id = format!("rogue{}", std::process::id());
    let (out_a, out_b) = (dir.path().join("a"), dir.path().join("b"));
    let common = ["--run-id", &id, "--no-plots", "--quiet", "--startup-timeout", "6"];
    let b = hosts.launch(&hosts.b, &[&[rogue.as_str(), "--host", "b"][..], &common[..]].concat(), &out_b);
    let mut a = hosts.launch(&hosts.a, &[&[good.as_str(), "--host", "a"][..], &common[..]].concat(), &out_a);
    let oa = a.wait(Duration::from_secs(30)).clone();
    let t = text(&oa);
    assert!(!oa.status.success(), "host a ran with a rogue host b:\n{t}");
    assert!(t.contains("f2 did not come up"), "{t}");
    let bridge_log = std::fs::read_to_string(out_a.join("logs").join("bridge-a.log")).unwrap_or_default();
    assert!(!bridge_log.contains("bridge of host b joined"), "{bridge_log}");
    drop((a, b));
    assert_clean(&id);
}

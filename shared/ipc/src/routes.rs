//! Which topics each host's bridge carries in a multi-host run (`[hosts]`, see
//! [`formation_core::hosts`]).

use crate::transport::Topic;
use formation_core::hosts::Hosts;

/// The topics one bridge carries.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Routes {
    /// From this host's iceoryx2 to Zenoh.
    pub outbound: Vec<Topic>,
    /// From Zenoh to this host's iceoryx2.
    pub inbound: Vec<Topic>,
}

/// What host `host`'s bridge forwards: topics published here that another host reads
/// (`outbound`), and topics published elsewhere that a process here reads (`inbound`).
pub fn routes(hosts: &Hosts, host: &str, robots: &[String]) -> Routes {
    let mut routes = Routes::default();
    for (topic, publisher, readers) in flows(robots) {
        let Some(from) = hosts.host_of(publisher) else { continue };
        let to: Vec<&str> = readers.iter().filter_map(|r| hosts.host_of(r)).collect();
        if from == host && to.iter().any(|h| *h != host) {
            routes.outbound.push(topic);
        } else if from != host && to.contains(&host) {
            routes.inbound.push(topic);
        }
    }
    routes
}

/// Every topic that can cross hosts, its publisher and its readers. (Truth, record and
/// progress stay on the main host: the sensor and the recorder are there.)
fn flows(robots: &[String]) -> Vec<(Topic, &str, Vec<&str>)> {
    let all: Vec<&str> = robots.iter().map(String::as_str).collect();
    let followers: Vec<&str> = all.iter().skip(1).copied().collect();
    let mut v = vec![
        (Topic::Measurement, "plant", all.clone()),
        (Topic::Scan, "sensor", all.clone()),
        (Topic::Leader, "leader", followers),
        (Topic::LeaderEvents, "leader", vec!["plant"]),
    ];
    for r in &all {
        v.push((Topic::Command(r.to_string()), *r, vec!["plant"]));
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plant, sensor, leader and f1 on host a, f2 on host b.
    fn split() -> Hosts {
        let text = r#"
ca = "ca.pem"
a = { processes = ["plant", "sensor", "leader", "f1"], listen = ["quic/192.0.2.1:7447"], cert = "a.pem", key = "a.key" }
b = { processes = ["f2"], connect = ["quic/192.0.2.1:7447"], cert = "b.pem", key = "b.key" }
"#;
        toml::from_str(text).unwrap()
    }

    fn robots() -> Vec<String> {
        vec!["leader".into(), "f1".into(), "f2".into()]
    }

    #[test]
    fn routes_follow_publishers_and_readers() {
        let h = split();
        assert!(h.validate(&robots(), false).is_ok());
        assert_eq!(h.main_host(), "a");
        let a = routes(&h, "a", &robots());
        assert_eq!(a.outbound, vec![Topic::Measurement, Topic::Scan, Topic::Leader]);
        assert_eq!(a.inbound, vec![Topic::Command("f2".into())]);
        let b = routes(&h, "b", &robots());
        assert_eq!(b.inbound, vec![Topic::Measurement, Topic::Scan, Topic::Leader]);
        assert_eq!(b.outbound, vec![Topic::Command("f2".into())]);
    }

    #[test]
    fn a_remote_leader_sends_its_events_to_the_main_host() {
        let mut h = split();
        h.hosts.get_mut("a").unwrap().processes.retain(|p| p != "leader");
        h.hosts.get_mut("b").unwrap().processes.push("leader".into());
        assert!(h.validate(&robots(), false).is_ok());
        let b = routes(&h, "b", &robots());
        assert!(b.outbound.contains(&Topic::LeaderEvents) && b.outbound.contains(&Topic::Leader));
        assert!(b.outbound.contains(&Topic::Command("leader".into())));
        assert!(routes(&h, "a", &robots()).inbound.contains(&Topic::LeaderEvents));
    }
}

//! Fault injection specs (`--inject kill:f1@5s`) and the supervision policy of a scenario.

use serde::{Deserialize, Serialize};
use std::fmt;

/// What to do to a process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FaultAction {
    /// SIGKILL: the process dies without cleaning up.
    Kill,
    /// SIGSTOP: the process hangs.
    Stop,
    /// SIGCONT: a stopped process goes on.
    Cont,
    /// A lying controller: for half a second it publishes non-finite commands (followers only).
    Lie,
}

/// What happened to a process, as the flight log and `summary.json → faults` record it: an
/// injected [`FaultAction`], or what the supervisor saw and did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FaultKind {
    /// SIGKILL injected.
    Kill,
    /// SIGSTOP injected.
    Stop,
    /// SIGCONT injected.
    Cont,
    /// A lying controller injected.
    Lie,
    /// The process ended by itself.
    Exit,
    /// The supervisor started it again.
    Restart,
}

impl FaultKind {
    /// Its name in `--inject`, the log and `summary.json`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Kill => "kill",
            Self::Stop => "stop",
            Self::Cont => "cont",
            Self::Lie => "lie",
            Self::Exit => "exit",
            Self::Restart => "restart",
        }
    }
}

impl From<FaultAction> for FaultKind {
    fn from(a: FaultAction) -> Self {
        match a {
            FaultAction::Kill => Self::Kill,
            FaultAction::Stop => Self::Stop,
            FaultAction::Cont => Self::Cont,
            FaultAction::Lie => Self::Lie,
        }
    }
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Which process.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum FaultTarget {
    /// A named process: `plant`, `sensor`, `leader`, `f1`, ….
    Named(String),
    /// A follower drawn at random (seeded by the scenario's noise seed) each time.
    RandomFollower,
    /// Any process of the run drawn at random each time: the plant, the sensor, the leader or a
    /// follower (a fault storm).
    Random,
}

/// When.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum FaultTime {
    /// Once, at run time t (s).
    At(f64),
    /// Every period (s), from one period on.
    Every(f64),
}

/// One injected fault: `ACTION:TARGET@TIME` (`kill:f1@5s`, `stop:leader@3s`,
/// `kill:random-follower@every:2s`, `lie:f2@5s`: NaN commands for 0.5 s), or
/// `delay:TARGET:DURATION` (`delay:f2:30ms`: that controller takes this much longer every tick).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Fault {
    /// A signal at a time.
    Signal {
        /// What.
        action: FaultAction,
        /// To whom.
        target: FaultTarget,
        /// When.
        time: FaultTime,
    },
    /// A slow controller.
    Delay {
        /// Which process.
        target: String,
        /// Extra time per tick (s).
        seconds: f64,
    },
}

/// Parses `5s`, `500ms`, `2.5` (seconds).
pub fn parse_duration(s: &str) -> Result<f64, String> {
    let s = s.trim();
    let (num, scale) = if let Some(n) = s.strip_suffix("ms") {
        (n, 1e-3)
    } else if let Some(n) = s.strip_suffix("us") {
        (n, 1e-6)
    } else if let Some(n) = s.strip_suffix('s') {
        (n, 1.0)
    } else {
        (s, 1.0)
    };
    let v: f64 = num.trim().parse().map_err(|_| format!("`{s}` is not a duration (e.g. 5s, 300ms)"))?;
    if !v.is_finite() || v < 0.0 {
        return Err(format!("`{s}`: a duration must be finite and >= 0"));
    }
    Ok(v * scale)
}

impl std::str::FromStr for Fault {
    type Err = String;
    fn from_str(spec: &str) -> Result<Self, String> {
        let bad = |why: &str| {
            format!(
                "--inject {spec}: {why} (examples: kill:f1@5s, stop:leader@3s, cont:leader@4s, kill:random-follower@every:2s, kill:random@every:500ms, delay:f2:30ms, kill:plant@10s)"
            )
        };
        let (action, rest) = spec.split_once(':').ok_or_else(|| bad("expected ACTION:TARGET@TIME"))?;
        if action == "delay" {
            let (target, d) = rest.split_once(':').ok_or_else(|| bad("expected delay:TARGET:DURATION"))?;
            let seconds = parse_duration(d).map_err(|e| bad(&e))?;
            return Ok(Fault::Delay { target: target.to_string(), seconds });
        }
        let action = [FaultAction::Kill, FaultAction::Stop, FaultAction::Cont, FaultAction::Lie]
            .into_iter()
            .find(|a| FaultKind::from(*a).as_str() == action)
            .ok_or_else(|| bad(&format!("unknown action `{action}`")))?;
        let (target, when) = rest.split_once('@').ok_or_else(|| bad("expected TARGET@TIME"))?;
        let target = match target {
            "random-follower" => FaultTarget::RandomFollower,
            "random" => FaultTarget::Random,
            "" => return Err(bad("no target")),
            t => FaultTarget::Named(t.to_string()),
        };
        let time = match when.strip_prefix("every:") {
            Some(p) => {
                let p = parse_duration(p).map_err(|e| bad(&e))?;
                if p <= 0.0 {
                    return Err(bad("a period must be > 0"));
                }
                FaultTime::Every(p)
            }
            None => FaultTime::At(parse_duration(when).map_err(|e| bad(&e))?),
        };
        Ok(Fault::Signal { action, target, time })
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Fault::Delay { target, seconds } => write!(f, "delay:{target}:{}ms", seconds * 1e3),
            Fault::Signal { action, target, time } => {
                let a = FaultKind::from(*action).as_str();
                let t = match target {
                    FaultTarget::Named(n) => n.as_str(),
                    FaultTarget::RandomFollower => "random-follower",
                    FaultTarget::Random => "random",
                };
                match time {
                    FaultTime::At(s) => write!(f, "{a}:{t}@{s}s"),
                    FaultTime::Every(s) => write!(f, "{a}:{t}@every:{s}s"),
                }
            }
        }
    }
}

/// `[supervision]`: what the launcher does when a process fails.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Supervision {
    /// `never` or `on-failure`.
    #[serde(default)]
    pub restart: RestartPolicy,
    /// Restarts per process at most.
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    /// Wait before a restart (ms). Unset: none for a process that had been running for 1 s
    /// or more since its last start, [`CRASH_LOOP_BACKOFF_MS`] for one that failed sooner (a
    /// crash loop does not spin).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub backoff_ms: Option<u64>,
    /// Faults to inject, as `--inject` specs.
    #[serde(default)]
    pub inject: Vec<String>,
}

impl Default for Supervision {
    fn default() -> Self {
        Self {
            restart: RestartPolicy::default(),
            max_restarts: default_max_restarts(),
            backoff_ms: None,
            inject: Vec::new(),
        }
    }
}

fn default_max_restarts() -> u32 {
    3
}
/// The wait before restarting a process in a crash loop when `backoff_ms` is unset (ms).
pub const CRASH_LOOP_BACKOFF_MS: u64 = 200;

/// Restart policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// A failed process stays down.
    #[default]
    Never,
    /// A failed process is started again (up to `max_restarts`, after `backoff_ms`).
    OnFailure,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fault_kind_has_one_name_in_inject_the_log_and_the_summary() {
        let all =
            [FaultKind::Kill, FaultKind::Stop, FaultKind::Cont, FaultKind::Lie, FaultKind::Exit, FaultKind::Restart];
        for k in all {
            assert_eq!(serde_json::to_value(k).unwrap(), serde_json::Value::from(k.as_str()));
            assert_eq!(k.to_string(), k.as_str());
        }
        for a in [FaultAction::Kill, FaultAction::Stop, FaultAction::Cont, FaultAction::Lie] {
            let spec = format!("{}:f1@5s", FaultKind::from(a));
            let f: Fault = spec.parse().unwrap();
            assert_eq!(
                f,
                Fault::Signal { action: a, target: FaultTarget::Named("f1".into()), time: FaultTime::At(5.0) }
            );
            assert_eq!(f.to_string(), spec);
        }
    }

    #[test]
    fn parses_the_issue_examples() {
        for s in [
            "kill:f1@5s",
            "stop:leader@3s",
            "cont:leader@4s",
            "kill:random-follower@every:2s",
            "kill:random@every:0.5s",
            "delay:f2:30ms",
            "kill:plant@10s",
            "lie:f2@5s",
        ] {
            let f: Fault = s.parse().unwrap_or_else(|e| panic!("{e}"));
            let again: Fault = f.to_string().parse().unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(f, again, "{s}");
        }
        assert_eq!(
            "kill:f1@5s".parse::<Fault>(),
            Ok(Fault::Signal {
                action: FaultAction::Kill,
                target: FaultTarget::Named("f1".into()),
                time: FaultTime::At(5.0)
            })
        );
        assert_eq!("delay:f2:30ms".parse::<Fault>(), Ok(Fault::Delay { target: "f2".into(), seconds: 0.03 }));
        assert!("explode:f1@1s".parse::<Fault>().unwrap_err().contains("unknown action"));
        assert!("kill:f1".parse::<Fault>().is_err());
        assert!("kill:f1@soon".parse::<Fault>().is_err());
        assert!("kill:random-follower@every:0s".parse::<Fault>().is_err());
    }
}

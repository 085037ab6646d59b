//! The semantic checks of a scenario beyond its types.

use super::*;

impl Scenario {
    /// Semantic checks beyond types; the message names the field path and the value.
    pub(super) fn validate(&self) -> Result<(), String> {
        fn finite(path: &str, v: f64) -> Result<(), String> {
            if v.is_finite() { Ok(()) } else { Err(format!("{path} = {v}: must be a finite number")) }
        }
        fn positive(path: &str, v: f64, what: &str) -> Result<(), String> {
            finite(path, v)?;
            if v > 0.0 { Ok(()) } else { Err(format!("{path} = {v}: {what} must be > 0")) }
        }
        fn non_negative(path: &str, v: f64, what: &str) -> Result<(), String> {
            finite(path, v)?;
            if v >= 0.0 { Ok(()) } else { Err(format!("{path} = {v}: {what} must be >= 0")) }
        }
        fn all<const N: usize>(
            path: &str,
            v: &[f64; N],
            f: impl Fn(&str, f64) -> Result<(), String>,
        ) -> Result<(), String> {
            v.iter().enumerate().try_for_each(|(i, x)| f(&format!("{path}[{i}]"), *x))
        }
        if self.name.trim().is_empty() {
            return Err("name = \"\": must not be empty".into());
        }
        positive("duration", self.duration, "a duration")?;
        positive("period", self.period, "a period")?;
        if self.duration > 86_400.0 {
            return Err(format!("duration = {}: at most 86400 s", self.duration));
        }
        if self.period > self.duration {
            return Err(format!("period = {}: longer than duration = {}", self.period, self.duration));
        }
        all("noise.sigma", &self.noise.sigma, |p, v| non_negative(p, v, "a standard deviation"))?;
        all("observer.q", &self.observer.q, |p, v| non_negative(p, v, "a variance"))?;
        all("observer.r_sigma", &self.observer.r_sigma, |p, v| positive(p, v, "a standard deviation"))?;
        all("observer.p0_sigma", &self.observer.p0_sigma, |p, v| positive(p, v, "a standard deviation"))?;
        all("gains.h", &self.gains.h, |p, v| positive(p, v, "a weight"))?;
        all("gains.n", &self.gains.n, |p, v| positive(p, v, "a weight"))?;
        all("gains.w", &self.gains.w, |p, v| positive(p, v, "a weight"))?;
        all("gains.m", &self.gains.m, |p, v| positive(p, v, "a weight"))?;
        positive("limits.v_max", self.limits.v_max, "a speed limit")?;
        positive("limits.omega_max", self.limits.omega_max, "a turn-rate limit")?;
        positive("limits.a_max", self.limits.a_max, "a deceleration")?;
        positive("limits.alpha_max", self.limits.alpha_max, "an angular deceleration")?;
        positive("safety.decay", self.safety.decay, "a decay rate")?;
        if self.safety.decay * self.period > 1.0 {
            return Err(format!(
                "safety.decay = {}: decay × period must be at most 1 (period = {})",
                self.safety.decay, self.period
            ));
        }
        positive("safety.lookahead", self.safety.lookahead, "a distance")?;
        positive("safety.robot_range", self.safety.robot_range, "a distance")?;
        positive("ioaa.d_s", self.ioaa.d_s, "a distance")?;
        positive("ioaa.d_r", self.ioaa.d_r, "a distance")?;
        positive("ioaa.d_l", self.ioaa.d_l, "a distance")?;
        non_negative("ioaa.margin", self.ioaa.margin, "a margin")?;
        positive("ioaa.filter_omega", self.ioaa.filter_omega, "a frequency")?;
        positive("ioaa.detour_time", self.ioaa.detour_time, "a duration")?;
        positive("ioaa.shape_speed", self.ioaa.shape_speed, "a speed")?;
        positive("ioaa.detour_speed", self.ioaa.detour_speed, "a speed")?;
        all("leader.initial", &self.leader.initial, finite)?;
        if let Some(e) = &self.leader.estimate {
            all("leader.estimate", e, finite)?;
        }
        let signal = |path: &str, s: &Signal| -> Result<(), String> {
            s.values().iter().try_for_each(|(k, v)| finite(&format!("{path}.{k}"), *v))
        };
        signal("leader.profile.v", &self.leader.profile.v)?;
        signal("leader.profile.omega", &self.leader.profile.omega)?;
        if let Some(sw) = &self.leader.switch {
            finite("leader.switch.at", sw.at)?;
            if !(sw.at > 0.0 && sw.at < self.duration) {
                return Err(format!("leader.switch.at = {}: must lie inside the run (0, {})", sw.at, self.duration));
            }
            signal("leader.switch.profile.v", &sw.profile.v)?;
            signal("leader.switch.profile.omega", &sw.profile.omega)?;
            let s0 = self.leader_initial();
            let u = self.leader.profile.at(sw.at);
            if let Err(e) =
                sw.constraint.correct(&s0, &u, &sw.profile.at(sw.at), &self.corrective_weights(), self.period)
            {
                let name = serde_json::to_string(&sw.constraint).unwrap_or_default();
                return Err(format!("leader.switch.constraint = {name}: {e}"));
            }
        }
        if let Some(p) = self.timing.priority.filter(|p| !(1..=99).contains(p)) {
            return Err(format!("timing.priority = {p}: a SCHED_FIFO priority is 1 to 99"));
        }
        if self.followers.is_empty() {
            return Err("followers = []: at least one follower is needed".into());
        }
        if self.followers.len() > MAX_FOLLOWERS {
            return Err(format!("followers: {} given, at most {MAX_FOLLOWERS} supported", self.followers.len()));
        }
        for (i, f) in self.followers.iter().enumerate() {
            positive(&format!("followers[{i}].l"), f.l, "a distance")?;
            finite(&format!("followers[{i}].phi"), f.phi)?;
            all(&format!("followers[{i}].initial"), &f.initial, finite)?;
            if let Some(e) = &f.estimate {
                all(&format!("followers[{i}].estimate"), e, finite)?;
            }
        }
        if self.obstacles.len() > MAX_OBSTACLES {
            return Err(format!("obstacles: {} given, at most {MAX_OBSTACLES} supported", self.obstacles.len()));
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            all(&format!("obstacles[{i}].position"), &o.position, finite)?;
        }
        let names = self.robot_names();
        for (i, spec) in self.supervision.inject.iter().enumerate() {
            let f: crate::faults::Fault =
                spec.parse().map_err(|e: String| format!("supervision.inject[{i}] = {spec:?}: {e}"))?;
            let target = match &f {
                crate::faults::Fault::Delay { target, .. } => Some(target.clone()),
                crate::faults::Fault::Signal { target: crate::faults::FaultTarget::Named(n), .. } => Some(n.clone()),
                _ => None,
            };
            if let crate::faults::Fault::Signal { action: crate::faults::FaultAction::Lie, target, time } = &f {
                let ok = matches!(time, crate::faults::FaultTime::At(_))
                    && matches!(target, crate::faults::FaultTarget::Named(n) if n.starts_with('f') && names.contains(n));
                if !ok {
                    return Err(format!(
                        "supervision.inject[{i}] = {spec:?}: lie takes a named follower and a time (lie:f2@5s)"
                    ));
                }
            }
            if let Some(t) = target {
                let bridge = self
                    .hosts
                    .as_ref()
                    .is_some_and(|h| t.strip_prefix("bridge-").is_some_and(|n| h.hosts.contains_key(n)));
                if t != "plant" && t != "sensor" && !bridge && !names.contains(&t) {
                    return Err(format!(
                        "supervision.inject[{i}] = {spec:?}: no process `{t}` (plant, sensor, {})",
                        names.join(", ")
                    ));
                }
            }
        }
        if let Some(h) = &self.hosts {
            h.validate(&names, self.timing.mode == TimingMode::Lockstep)?;
        }
        Ok(())
    }
}

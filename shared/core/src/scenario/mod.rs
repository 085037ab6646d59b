//! Scenario files: TOML through serde, validated on load, overridable with `--set KEY=VALUE`.
//!
//! Every error names where the scenario came from, the field path and the bad value, e.g.
//! `scenario.toml: followers[1].l = -1.5: a distance must be > 0`.
//!
//! Here the schema and loading; `embedded` holds the scenarios built in ([`EMBEDDED`]) and the
//! wedge; `validate` the semantic checks; [`overrides`] the `--set` editor.

use crate::control::{Constraint, CorrectiveWeights};
use crate::model::{Command, Pose};
use crate::sensor::MAX_OBSTACLES;
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use serde::de::{self, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize};
use std::fmt;
use std::path::Path;
use thiserror::Error;

mod embedded;
pub mod overrides;
mod validate;

pub use embedded::{EMBEDDED, embedded, wedge};
pub use overrides::apply_override;
use overrides::lookup;

/// Most followers a scenario may have (services are sized for it).
pub const MAX_FOLLOWERS: usize = 128;

/// A scenario that failed to load.
#[derive(Debug, Error, Clone, PartialEq)]
#[error("{origin}: {detail}")]
pub struct ScenarioError {
    /// Where the scenario came from (a file path, `embedded:NAME`, or `--set`).
    pub origin: String,
    /// What is wrong, naming the field path and the bad value.
    pub detail: String,
}

/// A signal of time: `offset + amplitude·sin(frequency·t + phase)`. In a file either a number
/// (a constant) or a table with any of those four keys.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Signal {
    /// Constant part.
    pub offset: f64,
    /// Amplitude of the sine.
    pub amplitude: f64,
    /// Angular frequency of the sine (rad/s).
    pub frequency: f64,
    /// Phase (rad).
    pub phase: f64,
}

impl Signal {
    /// The value at time `t` (s).
    #[inline]
    pub fn at(&self, t: f64) -> f64 {
        if self.amplitude == 0.0 {
            self.offset
        } else {
            self.offset + self.amplitude * (self.frequency * t + self.phase).sin()
        }
    }

    fn values(&self) -> [(&'static str, f64); 4] {
        [("offset", self.offset), ("amplitude", self.amplitude), ("frequency", self.frequency), ("phase", self.phase)]
    }
}

impl<'de> Deserialize<'de> for Signal {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Signal;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number or a table {offset, amplitude, frequency, phase}")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Signal, E> {
                Ok(Signal { offset: v, ..Signal::default() })
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Signal, E> {
                Ok(Signal { offset: v as f64, ..Signal::default() })
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Signal, E> {
                Ok(Signal { offset: v as f64, ..Signal::default() })
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Signal, A::Error> {
                let mut s = Signal::default();
                while let Some(key) = map.next_key::<String>()? {
                    let slot = match key.as_str() {
                        "offset" => &mut s.offset,
                        "amplitude" => &mut s.amplitude,
                        "frequency" => &mut s.frequency,
                        "phase" => &mut s.phase,
                        other => {
                            return Err(de::Error::unknown_field(
                                other,
                                &["offset", "amplitude", "frequency", "phase"],
                            ));
                        }
                    };
                    *slot = map.next_value::<f64>()?;
                }
                Ok(s)
            }
        }
        d.deserialize_any(V)
    }
}

/// The leader's velocity profile p: v(t), ω(t).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// v(t) (m/s).
    pub v: Signal,
    /// ω(t) (rad/s).
    pub omega: Signal,
}

impl Profile {
    /// u(t) = [v(t), ω(t)].
    #[inline]
    pub fn at(&self, t: f64) -> Command {
        Command::new(self.v.at(t), self.omega.at(t))
    }
}

/// A change of the trajectory constraint (the paper's part 2), handled by corrective control.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Switch {
    /// When the new profile takes over (s).
    pub at: f64,
    /// Which part of the state the change constrains (eq. (17)); only `heading` is solvable.
    #[serde(default = "default_constraint")]
    pub constraint: Constraint,
    /// The new profile p̄.
    pub profile: Profile,
}

fn default_constraint() -> Constraint {
    Constraint::Heading
}

/// The leader.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Leader {
    /// s_l(0) = [x, y, θ].
    pub initial: [f64; 3],
    /// The initial estimate of the leader's pose, for the leader and every follower's observer
    /// (defaults to `initial`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimate: Option<[f64; 3]>,
    /// The velocity profile p.
    pub profile: Profile,
    /// Optional switch to p̄.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub switch: Option<Switch>,
}

/// One follower: its slot and its start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Follower {
    /// l_i (m).
    pub l: f64,
    /// φ_i (rad, counter-clockwise from the leader's heading).
    pub phi: f64,
    /// s_fi(0).
    pub initial: [f64; 3],
    /// ŝ_fi(0) (defaults to `initial`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimate: Option<[f64; 3]>,
}

/// `[safety]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Safety {
    /// The safety mode.
    #[serde(default)]
    pub mode: SafetyMode,
    /// `filter` mode: α (1/s), how fast the distance margin may shrink (γ = α T).
    #[serde(default = "default_decay")]
    pub decay: f64,
    /// `filter` mode: look-ahead distance of the steering condition (m).
    #[serde(default = "default_lookahead")]
    pub lookahead: f64,
    /// `filter` mode: other robots within this distance are considered (m).
    #[serde(default = "default_robot_range")]
    pub robot_range: f64,
}

impl Default for Safety {
    fn default() -> Self {
        Self {
            mode: SafetyMode::default(),
            decay: default_decay(),
            lookahead: default_lookahead(),
            robot_range: default_robot_range(),
        }
    }
}

fn default_decay() -> f64 {
    20.0
}
fn default_lookahead() -> f64 {
    0.3
}
fn default_robot_range() -> f64 {
    4.0
}

/// How clearance is kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum SafetyMode {
    /// IOAA only, as published.
    #[default]
    Paper,
    /// IOAA plus the safety layer of [`crate::safety`] on every robot's command.
    Filter,
}

impl SafetyMode {
    /// The name scenario files and JSON use: `paper` or `filter`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::Filter => "filter",
        }
    }
}

/// `[timing]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Timing {
    /// The timing mode of `formation run`.
    #[serde(default)]
    pub mode: TimingMode,
    /// Realtime runs: the SCHED_FIFO priority (1-99) of the plant, sensor, leader and
    /// followers, with their memory locked; normal scheduling when absent. Ignored in
    /// lockstep, where the chain runs flat out and would starve the rest of the machine.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub priority: Option<u8>,
}

/// How the processes are clocked (SPEC §8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum TimingMode {
    /// The plant waits for every command of tick k: as fast as possible, same as `sim`.
    #[default]
    Lockstep,
    /// The plant ticks at 1/T on absolute deadlines.
    Realtime,
}

/// `[noise]`: measurement noise drawn by the plant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Noise {
    /// Whether measurements are noisy.
    #[serde(default)]
    pub enabled: bool,
    /// Seed of the generator.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Standard deviations of x, y, θ.
    #[serde(default = "default_r_sigma")]
    pub sigma: [f64; 3],
}

impl Default for Noise {
    fn default() -> Self {
        Self { enabled: false, seed: default_seed(), sigma: default_r_sigma() }
    }
}

fn default_seed() -> u64 {
    1
}
fn default_r_sigma() -> [f64; 3] {
    [0.02, 0.02, 0.01]
}

/// `[observer]`: the EKF's noise model (SPEC §2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Observer {
    /// Diagonal of Q (variances).
    #[serde(default = "default_q")]
    pub q: [f64; 3],
    /// Standard deviations whose squares are the diagonal of R.
    #[serde(default = "default_r_sigma")]
    pub r_sigma: [f64; 3],
    /// Standard deviations whose squares are the diagonal of P0.
    #[serde(default = "default_p0_sigma")]
    pub p0_sigma: [f64; 3],
}

impl Default for Observer {
    fn default() -> Self {
        Self { q: default_q(), r_sigma: default_r_sigma(), p0_sigma: default_p0_sigma() }
    }
}

fn default_q() -> [f64; 3] {
    [1e-6; 3]
}
fn default_p0_sigma() -> [f64; 3] {
    [0.1, 0.1, 0.05]
}

/// `[gains]`: diagonals of H, N (eq. (12)) and W, M (eq. (17)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// diag(H).
    #[serde(default = "default_h")]
    pub h: [f64; 3],
    /// diag(N).
    #[serde(default = "default_n")]
    pub n: [f64; 2],
    /// diag(W).
    #[serde(default = "default_w")]
    pub w: [f64; 3],
    /// diag(M).
    #[serde(default = "default_m")]
    pub m: [f64; 2],
}

impl Default for Gains {
    fn default() -> Self {
        Self { h: default_h(), n: default_n(), w: default_w(), m: default_m() }
    }
}

fn default_h() -> [f64; 3] {
    [10.0; 3]
}
fn default_n() -> [f64; 2] {
    [10.0; 2]
}
fn default_w() -> [f64; 3] {
    [1.0; 3]
}
fn default_m() -> [f64; 2] {
    [100.0, 10.0]
}

/// `[limits]`: what a robot can be commanded; commands are saturated to these.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// |v| ≤ v_max (m/s).
    #[serde(default = "default_v_max")]
    pub v_max: f64,
    /// |ω| ≤ omega_max (rad/s).
    #[serde(default = "default_omega_max")]
    pub omega_max: f64,
    /// Deceleration the plant brakes a lost robot with (m/s²).
    #[serde(default = "default_a_max")]
    pub a_max: f64,
    /// Angular deceleration the plant brakes a lost robot with (rad/s²).
    #[serde(default = "default_alpha_max")]
    pub alpha_max: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            v_max: default_v_max(),
            omega_max: default_omega_max(),
            a_max: default_a_max(),
            alpha_max: default_alpha_max(),
        }
    }
}

fn default_a_max() -> f64 {
    2.0
}
fn default_alpha_max() -> f64 {
    10.0
}

fn default_v_max() -> f64 {
    5.0
}
fn default_omega_max() -> f64 {
    10.0
}

/// `[ioaa]`: obstacle avoidance (SPEC §5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IoaaParams {
    /// d_s (m).
    #[serde(default = "default_d_s")]
    pub d_s: f64,
    /// d_r (m).
    #[serde(default = "default_d_r")]
    pub d_r: f64,
    /// d_l (m).
    #[serde(default = "default_d_l")]
    pub d_l: f64,
    /// Extra clearance on every IOAA bound (m).
    #[serde(default = "default_margin")]
    pub margin: f64,
    /// ω_n of the shape set-point filter (rad/s).
    #[serde(default = "default_filter_omega")]
    pub filter_omega: f64,
    /// `filter` mode: the fastest a slot may move relative to the leader while the shape
    /// changes (m/s).
    #[serde(default = "default_shape_speed")]
    pub shape_speed: f64,
    /// Duration of the Step 3 sideways ramp (s).
    #[serde(default = "default_detour_time")]
    pub detour_time: f64,
    /// `filter` mode: the detour's sideways rate stays about this or below (m/s).
    #[serde(default = "default_detour_speed")]
    pub detour_speed: f64,
}

impl Default for IoaaParams {
    fn default() -> Self {
        Self {
            d_s: default_d_s(),
            d_r: default_d_r(),
            d_l: default_d_l(),
            margin: default_margin(),
            filter_omega: default_filter_omega(),
            shape_speed: default_shape_speed(),
            detour_time: default_detour_time(),
            detour_speed: default_detour_speed(),
        }
    }
}

fn default_d_s() -> f64 {
    0.6
}
fn default_d_r() -> f64 {
    0.2
}
fn default_d_l() -> f64 {
    4.0
}
fn default_margin() -> f64 {
    0.1
}
fn default_filter_omega() -> f64 {
    2.5
}
fn default_shape_speed() -> f64 {
    1.0
}
fn default_detour_speed() -> f64 {
    0.4
}
fn default_detour_time() -> f64 {
    2.0
}

/// A point obstacle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    /// [x, y] (m).
    pub position: [f64; 2],
}

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name.
    pub name: String,
    /// One line saying what it shows.
    #[serde(default)]
    pub description: String,
    /// Run time (s).
    pub duration: f64,
    /// T_c (s).
    #[serde(default = "default_period")]
    pub period: f64,
    /// `[safety]`.
    #[serde(default)]
    pub safety: Safety,
    /// `[timing]`.
    #[serde(default)]
    pub timing: Timing,
    /// `[noise]`.
    #[serde(default)]
    pub noise: Noise,
    /// `[observer]`.
    #[serde(default)]
    pub observer: Observer,
    /// `[gains]`.
    #[serde(default)]
    pub gains: Gains,
    /// `[limits]`.
    #[serde(default)]
    pub limits: Limits,
    /// `[ioaa]`.
    #[serde(default)]
    pub ioaa: IoaaParams,
    /// `[leader]`.
    pub leader: Leader,
    /// `[[followers]]`, named f1, f2, … in order.
    pub followers: Vec<Follower>,
    /// `[[obstacles]]`.
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    /// `[supervision]`: restarts and injected faults of `formation run`.
    #[serde(default)]
    pub supervision: crate::faults::Supervision,
    /// `[hosts]`: the processes spread over several machines (see [`crate::hosts`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hosts: Option<crate::hosts::Hosts>,
}

fn default_period() -> f64 {
    0.01
}

impl Scenario {
    /// Loads an embedded scenario by name, or else a file by path, then applies `overrides`
    /// (`KEY=VALUE`, dotted paths) and validates.
    pub fn load(name_or_path: &str, overrides: &[String]) -> Result<Self, ScenarioError> {
        if let Some(text) = embedded(name_or_path) {
            return Self::from_toml(text, &format!("embedded:{name_or_path}"), overrides);
        }
        let path = Path::new(name_or_path);
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            origin: name_or_path.to_string(),
            detail: if e.kind() == std::io::ErrorKind::NotFound {
                format!(
                    "no such file, and not an embedded scenario (embedded: {})",
                    EMBEDDED.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
                )
            } else {
                format!("cannot read: {e}")
            },
        })?;
        let mut s = Self::from_toml(&text, name_or_path, overrides)?;
        if let (Some(h), Some(dir)) = (s.hosts.as_mut(), path.parent()) {
            let dir = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
            h.resolve_paths(&std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf()));
        }
        Ok(s)
    }

    /// Parses TOML text from `origin`, applies `overrides` and validates.
    pub fn from_toml(text: &str, origin: &str, overrides: &[String]) -> Result<Self, ScenarioError> {
        let err = |detail: String| ScenarioError { origin: origin.to_string(), detail };
        let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| err(format!("not valid TOML: {e}")))?;
        for o in overrides {
            apply_override(&mut table, o)
                .map_err(|detail| ScenarioError { origin: format!("{origin} (--set {o})"), detail })?;
        }
        let origin = if overrides.is_empty() {
            origin.to_string()
        } else {
            format!("{origin} with --set {}", overrides.join(" --set "))
        };
        let err = |detail: String| ScenarioError { origin: origin.clone(), detail };
        let value = toml::Value::Table(table.clone());
        let scenario: Scenario = serde_path_to_error::deserialize(value).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner().to_string();
            let shown = lookup(&table, &path).map(|v| format!(" = {v}")).unwrap_or_default();
            if path == "." || path.is_empty() { err(inner) } else { err(format!("{path}{shown}: {inner}")) }
        })?;
        scenario.validate().map_err(err)?;
        Ok(scenario)
    }

    /// Checks the scenario again after a change made in code (e.g. faults added from the
    /// command line), naming `origin` in the error.
    pub fn revalidate(&self, origin: &str) -> Result<(), ScenarioError> {
        self.validate().map_err(|detail| ScenarioError { origin: origin.to_string(), detail })
    }

    /// The scenario as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// Number of ticks after t = 0: N = duration / T (rounded); ticks run 0..=N.
    pub fn ticks(&self) -> u64 {
        (self.duration / self.period).round() as u64
    }

    /// Robot names: `leader`, `f1`, `f2`, ….
    pub fn robot_names(&self) -> Vec<String> {
        robot_names(self.followers.len())
    }

    /// The obstacle positions.
    pub fn obstacle_points(&self) -> Vec<Vector2<f64>> {
        self.obstacles.iter().map(|o| Vector2::new(o.position[0], o.position[1])).collect()
    }

    /// s_l(0).
    pub fn leader_initial(&self) -> Pose {
        Pose::from(self.leader.initial)
    }

    /// The initial estimate of the leader's pose.
    pub fn leader_estimate(&self) -> Pose {
        Pose::from(self.leader.estimate.unwrap_or(self.leader.initial))
    }

    /// H and N of eq. (12).
    pub fn lqr_weights(&self) -> (Matrix3<f64>, Matrix2<f64>) {
        (Matrix3::from_diagonal(&Vector3::from(self.gains.h)), Matrix2::from_diagonal(&Vector2::from(self.gains.n)))
    }

    /// W and M of eq. (17).
    pub fn corrective_weights(&self) -> CorrectiveWeights {
        CorrectiveWeights {
            w: Matrix3::from_diagonal(&Vector3::from(self.gains.w)),
            m: Matrix2::from_diagonal(&Vector2::from(self.gains.m)),
        }
    }

    /// The observer's Q, R, P0.
    pub fn observer_noise(&self) -> crate::ekf::ObserverNoise {
        let sq = |s: [f64; 3]| Matrix3::from_diagonal(&Vector3::new(s[0] * s[0], s[1] * s[1], s[2] * s[2]));
        crate::ekf::ObserverNoise {
            q: Matrix3::from_diagonal(&Vector3::from(self.observer.q)),
            r: sq(self.observer.r_sigma),
            p0: sq(self.observer.p0_sigma),
        }
    }

    /// The margin (m) added to d_s between robots for measurement noise: robots read each
    /// other's positions from the plant's measurements, so with noise on a measured distance
    /// is off by the noise of both. The stated bound is 5 σ of that difference:
    /// 5 · √(σ_x² + σ_y²) of the observer's R (`observer.r_sigma`), 0 with noise off. (A 5 σ
    /// Gaussian tail is 3·10⁻⁷ per tick.)
    pub fn noise_margin(&self) -> f64 {
        if self.noise.enabled { 5.0 * self.observer.r_sigma[0].hypot(self.observer.r_sigma[1]) } else { 0.0 }
    }

    /// The safety filter of one robot, if the mode has one.
    pub fn safety_filter(&self) -> Option<crate::safety::SafetyFilter> {
        (self.safety.mode == SafetyMode::Filter).then(|| {
            crate::safety::SafetyFilter::new(
                crate::safety::SafetyParams {
                    decay: self.safety.decay,
                    lookahead: self.safety.lookahead,
                    robot_range: self.safety.robot_range,
                    robot_margin: self.noise_margin(),
                },
                self.ioaa.d_s,
                self.period,
                self.limits.v_max,
                self.limits.omega_max,
            )
        })
    }

    /// The IOAA parameters.
    pub fn ioaa_config(&self) -> crate::ioaa::IoaaConfig {
        crate::ioaa::IoaaConfig {
            d_s: self.ioaa.d_s,
            d_r: self.ioaa.d_r,
            d_l: self.ioaa.d_l,
            margin: self.ioaa.margin,
            filter_omega: self.ioaa.filter_omega,
            shape_speed: if self.safety.mode == SafetyMode::Filter { self.ioaa.shape_speed } else { f64::INFINITY },
            detour_time: self.ioaa.detour_time,
            detour_speed: if self.safety.mode == SafetyMode::Filter { self.ioaa.detour_speed } else { f64::INFINITY },
            period: self.period,
            clear_all: self.safety.mode == SafetyMode::Filter,
        }
    }

    /// Time of tick k: k / (1/T) when 1/T is an integer (so t prints as 0.03, not
    /// 0.030000000000000002), else k·T.
    #[inline]
    pub fn time(&self, k: u64) -> f64 {
        let rate = 1.0 / self.period;
        if (rate - rate.round()).abs() < 1e-9 { k as f64 / rate.round() } else { k as f64 * self.period }
    }
}
/// The naming rule of robots, in every process, file and message: robot 0 is `leader`,
/// robot i ≥ 1 (follower i, slot i) is `f<i>`.
pub fn robot_name(index: usize) -> String {
    if index == 0 { "leader".to_string() } else { format!("f{index}") }
}

/// The names of a leader and `followers` followers, robot 0 first.
pub fn robot_names(followers: usize) -> Vec<String> {
    (0..=followers).map(robot_name).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robots_are_named_leader_then_f_and_their_slot() {
        assert_eq!(robot_names(2), ["leader", "f1", "f2"]);
        assert_eq!(robot_name(12), "f12");
        assert_eq!(Scenario::load("paper-part1", &[]).unwrap().robot_names(), robot_names(2));
    }

    fn base() -> String {
        embedded("paper-part1").unwrap_or_default().to_string()
    }

    fn err_of(text: &str, overrides: &[&str]) -> String {
        let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        match Scenario::from_toml(text, "bad.toml", &o) {
            Ok(_) => panic!("accepted: {overrides:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn safety_mode_names_match_serde() {
        for m in [SafetyMode::Paper, SafetyMode::Filter] {
            assert_eq!(serde_json::to_value(m).ok(), Some(serde_json::Value::from(m.as_str())));
        }
    }

    #[test]
    fn every_embedded_scenario_loads_and_round_trips() {
        for (name, _) in EMBEDDED {
            let s = Scenario::load(name, &[]).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(&s.name, name);
            assert!(!s.description.is_empty());
            let back = Scenario::from_toml(&s.to_toml(), "round-trip", &[]).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(back, s);
        }
    }

    #[test]
    fn unknown_key_is_named() {
        let e = err_of(&base().replace("[safety]", "[safety]\nmood = 1"), &[]);
        assert!(e.starts_with("bad.toml: "), "{e}");
        assert!(e.contains("safety") && e.contains("mood"), "{e}");
    }

    #[test]
    fn wrong_type_is_named_with_value() {
        let e = err_of(&base().replace("duration = 30.0", "duration = \"long\""), &[]);
        assert!(e.contains("duration") && e.contains("long"), "{e}");
        let e = err_of(&base(), &["followers[1].l=\"far\""]);
        assert!(e.contains("followers[1].l") && e.contains("far"), "{e}");
    }

    #[test]
    fn a_realtime_priority_is_a_sched_fifo_one() {
        let ok =
            Scenario::from_toml(&base(), "bad.toml", &["timing.priority=50".into()]).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(ok.timing.priority, Some(50));
        let back = Scenario::from_toml(&ok.to_toml(), "round-trip", &[]).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(back.timing.priority, Some(50));
        for bad in ["0", "100"] {
            let e = err_of(&base(), &[&format!("timing.priority={bad}")]);
            assert!(e.contains(&format!("timing.priority = {bad}")) && e.contains("1 to 99"), "{e}");
        }
        let e = err_of(&base(), &["timing.priority=300"]);
        assert!(e.contains("timing.priority"), "{e}");
    }

    #[test]
    fn non_finite_rejected() {
        let e = err_of(&base(), &["followers[0].phi=nan"]);
        assert!(e.contains("followers[0].phi = NaN") && e.contains("finite"), "{e}");
        let e = err_of(&base(), &["leader.initial=[2.0, inf, 0.0]"]);
        assert!(e.contains("leader.initial[1] = inf"), "{e}");
    }

    #[test]
    fn non_positive_distance_or_period_rejected() {
        let e = err_of(&base(), &["followers[1].l=-1.5"]);
        assert_eq!(e, "bad.toml with --set followers[1].l=-1.5: followers[1].l = -1.5: a distance must be > 0");
        let e = err_of(&base(), &["period=0"]);
        assert!(e.contains("period = 0: a period must be > 0"), "{e}");
        let e = err_of(&base(), &["ioaa.d_s=0"]);
        assert!(e.contains("ioaa.d_s = 0"), "{e}");
        let e = err_of(&base(), &["duration=-3"]);
        assert!(e.contains("duration = -3"), "{e}");
    }

    #[test]
    fn follower_count_limits() {
        let none = base().split("[[followers]]").next().unwrap_or_default().to_string() + "followers = []\n";
        let e = err_of(&none, &[]);
        assert!(e.contains("followers = []"), "{e}");
        let mut many = base();
        // paper-part1 has 2: one more than the most.
        for _ in 0..MAX_FOLLOWERS - 1 {
            many += "\n[[followers]]\nl = 1.5\nphi = 3.0\ninitial = [0.0, 0.0, 0.0]\n";
        }
        let e = err_of(&many, &[]);
        assert!(e.contains(&format!("{} given, at most {MAX_FOLLOWERS}", MAX_FOLLOWERS + 1)), "{e}");
    }

    #[test]
    fn too_many_obstacles() {
        let mut t = base();
        for i in 0..33 {
            t += &format!("\n[[obstacles]]\nposition = [{i}.0, 50.0]\n");
        }
        let e = err_of(&t, &[]);
        assert!(e.contains("obstacles: 33 given, at most 32"), "{e}");
    }

    #[test]
    fn singular_constraint_rejected() {
        let e = err_of(embedded("paper-part2").unwrap_or_default(), &["leader.switch.constraint=position"]);
        assert!(e.contains("leader.switch.constraint = \"position\"") && e.contains("singular"), "{e}");
    }

    #[test]
    fn overrides_apply_and_validate() {
        let o = vec!["duration=5".to_string(), "safety.mode=paper".to_string(), "followers.1.l=2.0".to_string()];
        let s = Scenario::load("paper-part3", &o).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.duration, 5.0);
        assert_eq!(s.followers[1].l, 2.0);
        assert_eq!(s.ticks(), 500);
        let e = err_of(&base(), &["safety.mode=reckless"]);
        assert!(e.contains("safety.mode") && e.contains("reckless"), "{e}");
        let e = err_of(&base(), &["followers[5].l=1"]);
        assert!(e.contains("index 5 is out of range"), "{e}");
        let e = err_of(&base(), &["nonsense"]);
        assert!(e.contains("not KEY=VALUE"), "{e}");
        let e = err_of(&base(), &["noise.sigma=[0.1, -0.1, 0.1]"]);
        assert!(e.contains("noise.sigma[1] = -0.1"), "{e}");
    }

    #[test]
    fn missing_file_names_embedded() {
        let e = Scenario::load("/nonexistent/x.toml", &[]).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/x.toml") && e.contains("paper-part3"), "{e}");
    }

    #[test]
    fn times_print_cleanly() {
        let s = Scenario::load("paper-part1", &[]).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.time(3).to_string(), "0.03");
        assert_eq!(s.time(1400), 14.0);
        assert_eq!(s.ticks(), 3000);
    }
}

//! Scenario files: TOML through serde, validated on load, overridable with `--set KEY=VALUE`.
//!
//! Every error names where the scenario came from, the field path and the bad value, e.g.
//! `scenario.toml: followers[1].l = -1.5: a distance must be > 0`.

use crate::control::{Constraint, CorrectiveWeights};
use crate::model::{Command, Pose};
use crate::sensor::MAX_OBSTACLES;
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use serde::de::{self, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize};
use std::fmt;
use std::path::Path;
use thiserror::Error;

/// Most followers a scenario may have (services are sized for it).
pub const MAX_FOLLOWERS: usize = 64;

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
    /// Duration of the Step 3 sideways ramp (s).
    #[serde(default = "default_detour_time")]
    pub detour_time: f64,
}

impl Default for IoaaParams {
    fn default() -> Self {
        Self {
            d_s: default_d_s(),
            d_r: default_d_r(),
            d_l: default_d_l(),
            margin: default_margin(),
            filter_omega: default_filter_omega(),
            detour_time: default_detour_time(),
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

/// The embedded scenarios: name and TOML text.
pub const EMBEDDED: &[(&str, &str)] = &[
    ("paper-part1", include_str!("../scenarios/paper-part1.toml")),
    ("paper-part2", include_str!("../scenarios/paper-part2.toml")),
    ("paper-part3", include_str!("../scenarios/paper-part3.toml")),
    ("branch-b1", include_str!("../scenarios/branch-b1.toml")),
    ("branch-b2", include_str!("../scenarios/branch-b2.toml")),
    ("branch-b3", include_str!("../scenarios/branch-b3.toml")),
    ("branch-b4", include_str!("../scenarios/branch-b4.toml")),
    ("branch-b5", include_str!("../scenarios/branch-b5.toml")),
    ("branch-b6", include_str!("../scenarios/branch-b6.toml")),
];

/// The TOML text of embedded scenario `base` with its followers replaced by `n` followers on a
/// wedge behind the leader (rows 1.2 m apart, 1 m either side), each starting at its slot of
/// the leader's initial pose (2, 2) with heading `heading`: for scaling runs and tests.
pub fn wedge(base: &str, n: usize, heading: f64) -> String {
    let mut t = embedded(base).unwrap_or_default().split("[[followers]]").next().unwrap_or_default().to_string();
    for i in 0..n {
        let (x, y, l, phi) = wedge_member(i);
        t += &format!("\n[[followers]]\nl = {l}\nphi = {phi}\ninitial = [{}, {}, {heading}]\n", 2.0 - y, 2.0 + x);
    }
    t
}

/// Follower `i` (0-based) of the wedge: its place in the leader's body frame (x forward, y
/// left; rows 1.2 m apart, 1 m either side, left first) and its slot l, φ.
fn wedge_member(i: usize) -> (f64, f64, f64, f64) {
    let side = if i % 2 == 0 { 1.0 } else { -1.0 };
    let row = (i / 2 + 1) as f64;
    let (x, y) = (-1.2 * row, side * row);
    (x, y, x.hypot(y), y.atan2(x).rem_euclid(std::f64::consts::TAU))
}

impl Scenario {
    /// This scenario with its followers replaced by `n` on the wedge of [`wedge`], placed
    /// around the leader's initial pose (each at its slot, with the leader's heading), and
    /// validated again.
    pub fn with_wedge(&self, n: usize) -> Result<Self, ScenarioError> {
        let mut s = self.clone();
        let [lx, ly, lth] = s.leader.initial;
        let (sin, cos) = lth.sin_cos();
        s.followers = (0..n)
            .map(|i| {
                let (x, y, l, phi) = wedge_member(i);
                Follower { l, phi, initial: [lx + cos * x - sin * y, ly + sin * x + cos * y, lth], estimate: None }
            })
            .collect();
        s.name = format!("{} (wedge of {n})", self.name);
        Self::from_toml(&s.to_toml(), &s.name, &[])
    }
}

/// The TOML text of an embedded scenario.
pub fn embedded(name: &str) -> Option<&'static str> {
    EMBEDDED.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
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
        std::iter::once("leader".to_string()).chain((1..=self.followers.len()).map(|i| format!("f{i}"))).collect()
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
            detour_time: self.ioaa.detour_time,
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

    /// Semantic checks beyond types; the message names the field path and the value.
    fn validate(&self) -> Result<(), String> {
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

/// Looks up a serde_path_to_error path (`a.b[1].c`) in a TOML table, for error messages.
fn lookup<'a>(table: &'a toml::Table, path: &str) -> Option<&'a toml::Value> {
    let mut cur: Option<&toml::Value> = None;
    for seg in split_path(path).ok()? {
        cur = match (cur, seg) {
            (None, Seg::Key(k)) => table.get(&k),
            (Some(toml::Value::Table(t)), Seg::Key(k)) => t.get(&k),
            (Some(toml::Value::Array(a)), Seg::Index(i)) => a.get(i),
            _ => None,
        };
        cur?;
    }
    cur
}

enum Seg {
    Key(String),
    Index(usize),
}

/// Splits `a.b[1].c` (or `a.b.1.c`) into segments.
fn split_path(path: &str) -> Result<Vec<Seg>, String> {
    let mut out = Vec::new();
    for part in path.split('.') {
        let (name, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if name.is_empty() && rest.is_empty() {
            return Err(format!("empty segment in key path `{path}`"));
        }
        if !name.is_empty() {
            match name.parse::<usize>() {
                Ok(i) if !out.is_empty() => out.push(Seg::Index(i)),
                _ => out.push(Seg::Key(name.to_string())),
            }
        }
        while let Some(r) = rest.strip_prefix('[') {
            let end = r.find(']').ok_or_else(|| format!("unclosed `[` in key path `{path}`"))?;
            let idx =
                r[..end].parse::<usize>().map_err(|_| format!("bad index `{}` in key path `{path}`", &r[..end]))?;
            out.push(Seg::Index(idx));
            rest = &r[end + 1..];
        }
        if !rest.is_empty() {
            return Err(format!("unexpected `{rest}` in key path `{path}`"));
        }
    }
    Ok(out)
}

/// Applies one `KEY=VALUE` override. VALUE is read as a TOML value (`5`, `0.5`, `true`,
/// `[1, 2, 3]`, `"paper"`), or else taken as a string (`safety.mode=paper`).
pub fn apply_override(table: &mut toml::Table, spec: &str) -> Result<(), String> {
    let (key, raw) = spec.split_once('=').ok_or_else(|| format!("`{spec}` is not KEY=VALUE"))?;
    let key = key.trim();
    let raw = raw.trim();
    let value = match format!("v = {raw}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").unwrap_or(toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.to_string()),
    };
    let segs = split_path(key)?;
    let Some((last, init)) = segs.split_last() else {
        return Err(format!("empty key in `{spec}`"));
    };
    let mut root = toml::Value::Table(std::mem::take(table));
    let result = set_in(&mut root, key, init, last, value);
    if let toml::Value::Table(t) = root {
        *table = t;
    }
    result
}

fn set_in(root: &mut toml::Value, key: &str, init: &[Seg], last: &Seg, value: toml::Value) -> Result<(), String> {
    let mut cur = root;
    for seg in init {
        cur = match (cur, seg) {
            (toml::Value::Table(t), Seg::Key(k)) => {
                t.entry(k.clone()).or_insert_with(|| toml::Value::Table(toml::Table::new()))
            }
            (toml::Value::Array(a), Seg::Index(i)) => {
                let n = a.len();
                a.get_mut(*i).ok_or_else(|| format!("{key}: index {i} is out of range (the list has {n} entries)"))?
            }
            (v, _) => return Err(format!("{key}: cannot descend into a {}", v.type_str())),
        };
    }
    match (cur, last) {
        (toml::Value::Table(t), Seg::Key(k)) => {
            t.insert(k.clone(), value);
        }
        (toml::Value::Array(a), Seg::Index(i)) => {
            let n = a.len();
            *a.get_mut(*i).ok_or_else(|| format!("{key}: index {i} is out of range (the list has {n} entries)"))? =
                value;
        }
        (v, _) => return Err(format!("{key}: cannot set a field inside a {}", v.type_str())),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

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
        for _ in 0..63 {
            many += "\n[[followers]]\nl = 1.5\nphi = 3.0\ninitial = [0.0, 0.0, 0.0]\n";
        }
        let e = err_of(&many, &[]);
        assert!(e.contains("65 given, at most 64"), "{e}");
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

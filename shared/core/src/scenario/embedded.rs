//! The scenarios built into the binaries, and the wedge of N followers.

use super::*;

/// The embedded scenarios: name and TOML text.
pub const EMBEDDED: &[(&str, &str)] = &[
    ("paper-part1", include_str!("../../scenarios/paper-part1.toml")),
    ("paper-part2", include_str!("../../scenarios/paper-part2.toml")),
    ("paper-part3", include_str!("../../scenarios/paper-part3.toml")),
    ("branch-b1", include_str!("../../scenarios/branch-b1.toml")),
    ("branch-b2", include_str!("../../scenarios/branch-b2.toml")),
    ("branch-b3", include_str!("../../scenarios/branch-b3.toml")),
    ("branch-b4", include_str!("../../scenarios/branch-b4.toml")),
    ("branch-b5", include_str!("../../scenarios/branch-b5.toml")),
    ("branch-b6", include_str!("../../scenarios/branch-b6.toml")),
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

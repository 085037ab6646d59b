//! The run: the columns of `trajectory.csv` and the parts of `summary.json` and
//! `scenario.toml` the figures are drawn from, and polylines of its data.

use super::MAX_POINTS;
use anyhow::{Context, anyhow, bail};
use formation_core::record::CSV_HEADER;
use formation_core::scenario::Scenario;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::ops::Range;
use std::path::Path;

// ---------------------------------------------------------------------------------------------
// The run

/// One robot's columns of trajectory.csv.
#[derive(Debug, Default, Clone)]
pub(super) struct Track {
    pub(super) name: String,
    pub(super) t: Vec<f64>,
    pub(super) x: Vec<f64>,
    pub(super) y: Vec<f64>,
    pub(super) theta: Vec<f64>,
    pub(super) x_hat: Vec<f64>,
    pub(super) y_hat: Vec<f64>,
    pub(super) theta_hat: Vec<f64>,
    pub(super) x_d: Vec<f64>,
    pub(super) y_d: Vec<f64>,
    pub(super) l: Vec<f64>,
    pub(super) phi: Vec<f64>,
}

impl Track {
    /// The index of the tick nearest `t` (rows are evenly spaced in time).
    pub(super) fn index_at(&self, t: f64) -> usize {
        let dt = if self.t.len() > 1 { self.t[1] - self.t[0] } else { 0.0 };
        self.t.partition_point(|&s| s <= t + 0.5 * dt).saturating_sub(1)
    }
}

/// An IOAA event of summary.json.
#[derive(Debug, Clone, Deserialize)]
pub(super) struct Event {
    pub(super) t: f64,
    pub(super) obstacle: u16,
    pub(super) kind: String,
    pub(super) decision: String,
}

/// The parts of summary.json the figures use.
#[derive(Debug, Deserialize)]
struct SummaryIn {
    scenario: String,
    #[serde(default)]
    safety_mode: Option<String>,
    clearance_required: f64,
    #[serde(default)]
    robots: BTreeMap<String, RobotIn>,
    #[serde(default)]
    ioaa_events: Vec<Event>,
}

#[derive(Debug, Deserialize)]
struct RobotIn {
    #[serde(default)]
    settle_time: Option<f64>,
}

/// Everything the figures are drawn from.
#[derive(Debug)]
pub struct RunData {
    pub(super) name: String,
    pub(super) description: String,
    pub(super) safety_mode: Option<String>,
    pub(super) d_s: f64,
    pub(super) d_r: f64,
    pub(super) obstacles: Vec<[f64; 2]>,
    pub(super) robots: Vec<Track>,
    pub(super) events: Vec<Event>,
    pub(super) settle: BTreeMap<String, Option<f64>>,
}

impl RunData {
    /// Reads `dir/trajectory.csv`, `dir/summary.json` and `dir/scenario.toml`.
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        if !dir.is_dir() {
            bail!("{}: no such run directory", dir.display());
        }
        let scenario_path = dir.join("scenario.toml");
        let text = std::fs::read_to_string(&scenario_path)
            .with_context(|| format!("cannot read {}", scenario_path.display()))?;
        let scenario = Scenario::from_toml(&text, &scenario_path.display().to_string(), &[])?;
        let summary_path = dir.join("summary.json");
        let text = std::fs::read_to_string(&summary_path)
            .with_context(|| format!("cannot read {}", summary_path.display()))?;
        let summary: SummaryIn =
            serde_json::from_str(&text).with_context(|| format!("{}: not a run summary", summary_path.display()))?;
        let robots = read_csv(&dir.join("trajectory.csv"))?;
        let clearance = scenario.ioaa.d_r + scenario.ioaa.d_s;
        if (clearance - summary.clearance_required).abs() > 1e-9 {
            bail!(
                "{}: clearance_required = {} but {} has d_r + d_s = {clearance}: files of different runs?",
                summary_path.display(),
                summary.clearance_required,
                scenario_path.display()
            );
        }
        Ok(Self {
            name: summary.scenario,
            description: scenario.description.clone(),
            safety_mode: summary.safety_mode,
            d_s: scenario.ioaa.d_s,
            d_r: scenario.ioaa.d_r,
            obstacles: scenario.obstacles.iter().map(|o| o.position).collect(),
            robots,
            events: summary.ioaa_events,
            settle: summary.robots.into_iter().map(|(k, v)| (k, v.settle_time)).collect(),
        })
    }

    pub(super) fn t_range(&self) -> Range<f64> {
        let t = &self.robots[0].t;
        let (a, b) = (t.first().copied().unwrap_or(0.0), t.last().copied().unwrap_or(1.0));
        if b > a { a..b } else { a..a + 1.0 }
    }

    pub(super) fn followers(&self) -> impl Iterator<Item = (usize, &Track)> {
        self.robots.iter().enumerate().skip(1)
    }
}

fn read_csv(path: &Path) -> anyhow::Result<Vec<Track>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default();
    if header != CSV_HEADER {
        bail!("{}: line 1 is `{header}`, expected the header `{CSV_HEADER}`", path.display());
    }
    let columns: Vec<&str> = CSV_HEADER.split(',').collect();
    let mut robots: Vec<Track> = Vec::new();
    let mut v = [0.0; 14];
    for (i, line) in lines.enumerate() {
        if line.is_empty() {
            continue;
        }
        let n = i + 2;
        let mut name = "";
        let mut count = 0;
        for (c, f) in line.split(',').enumerate() {
            count = c + 1;
            if c >= columns.len() {
                continue;
            }
            if c == 1 {
                name = f;
            } else {
                v[c] = f
                    .parse()
                    .map_err(|_| anyhow!("{}: line {n}: {} = `{f}`: not a number", path.display(), columns[c]))?;
            }
        }
        if count != columns.len() {
            bail!("{}: line {n}: {count} fields, expected {}", path.display(), columns.len());
        }
        let k = match robots.iter().position(|r| r.name == name) {
            Some(k) => k,
            None => {
                robots.push(Track { name: name.to_string(), ..Track::default() });
                robots.len() - 1
            }
        };
        let r = &mut robots[k];
        r.t.push(v[0]);
        r.x.push(v[2]);
        r.y.push(v[3]);
        r.theta.push(v[4]);
        r.x_hat.push(v[5]);
        r.y_hat.push(v[6]);
        r.theta_hat.push(v[7]);
        r.x_d.push(v[8]);
        r.y_d.push(v[9]);
        r.l.push(v[12]);
        r.phi.push(v[13]);
    }
    let Some(first) = robots.first() else { bail!("{}: no rows", path.display()) };
    if first.name != "leader" {
        bail!("{}: the first robot is `{}`, expected `leader`", path.display(), first.name);
    }
    if let Some(r) = robots.iter().find(|r| r.t.len() != first.t.len()) {
        bail!("{}: {} has {} rows but leader has {}", path.display(), r.name, r.t.len(), first.t.len());
    }
    Ok(robots)
}

// ---------------------------------------------------------------------------------------------
// Data helpers

/// Polylines of data points, broken where data is missing.
pub(super) type Lines = Vec<Vec<(f64, f64)>>;

/// Lines of the points `f(k)` for every `stride`-th k < n (at most MAX_POINTS, and always the
/// last one), broken where a coordinate is not finite.
pub(super) fn points(n: usize, f: impl Fn(usize) -> (f64, f64)) -> Lines {
    let stride = n.div_ceil(MAX_POINTS).max(1);
    let last = (n > 0 && (n - 1) % stride != 0).then(|| n - 1);
    let mut out = vec![Vec::new()];
    for k in (0..n).step_by(stride).chain(last) {
        let p = f(k);
        if p.0.is_finite() && p.1.is_finite() {
            if let Some(line) = out.last_mut() {
                line.push(p);
            }
        } else if out.last().is_some_and(|l| !l.is_empty()) {
            out.push(Vec::new());
        }
    }
    out.retain(|l| !l.is_empty());
    out
}

/// [`points`] `(t_k, f(k))`.
pub(super) fn series(t: &[f64], f: impl Fn(usize) -> f64) -> Lines {
    points(t.len(), |k| (t[k], f(k)))
}

/// Cuts the parts of `lines` above `hi` out (interpolating at the crossings).
pub(super) fn clip_above(lines: &[Vec<(f64, f64)>], hi: f64) -> Lines {
    let mut out = Vec::new();
    let cross = |a: (f64, f64), b: (f64, f64)| (a.0 + (b.0 - a.0) * (hi - a.1) / (b.1 - a.1), hi);
    for line in lines {
        let mut cur: Vec<(f64, f64)> = Vec::new();
        let mut prev: Option<(f64, f64)> = None;
        for &p in line {
            match prev {
                Some(q) => match (q.1 <= hi, p.1 <= hi) {
                    (true, true) => cur.push(p),
                    (true, false) => {
                        cur.push(cross(q, p));
                        out.push(std::mem::take(&mut cur));
                    }
                    (false, true) => {
                        cur.push(cross(q, p));
                        cur.push(p);
                    }
                    (false, false) => {}
                },
                None if p.1 <= hi => cur.push(p),
                None => {}
            }
            prev = Some(p);
        }
        out.push(cur);
    }
    out.retain(|l| l.len() > 1);
    out
}

pub(super) fn max_of<'a>(lines: impl IntoIterator<Item = &'a Vec<(f64, f64)>>) -> f64 {
    lines.into_iter().flatten().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max)
}

pub(super) fn min_positive_of<'a>(lines: impl IntoIterator<Item = &'a Vec<(f64, f64)>>) -> f64 {
    lines.into_iter().flatten().map(|p| p.1).filter(|v| *v > 0.0).fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clipping_interpolates_at_the_cut() {
        let out = clip_above(&[vec![(0.0, 0.0), (1.0, 2.0), (2.0, 0.0)]], 1.0);
        assert_eq!(out, vec![vec![(0.0, 0.0), (0.5, 1.0)], vec![(1.5, 1.0), (2.0, 0.0)]]);
    }

    #[test]
    fn series_keeps_the_last_point_and_breaks_at_nan() {
        let t: Vec<f64> = (0..10).map(f64::from).collect();
        let s = series(&t, |k| if k == 4 { f64::NAN } else { k as f64 });
        assert_eq!(s.len(), 2);
        assert_eq!(s[1].last(), Some(&(9.0, 9.0)));
    }
}

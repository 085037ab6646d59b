//! A way round obstacles to the tracked slot (`filter` mode).
//!
//! The tracking law ([`crate::tracking`]) and the safety layer are local: a follower whose
//! slot lies beyond a pair of obstacles closer together than the clearance drives into the gap
//! and is held there by the safety layer for good (a local minimum of every potential-like law:
//! seen in random fields, a follower standing still 4 m from its slot for 25 s). This module
//! finds the shortest way round, in the plane with the obstacles' discs removed, by the
//! visibility-graph method (Lozano-Pérez and Wesley, "An algorithm for planning collision-free
//! paths among polyhedral obstacles", CACM 22(10), 1979), with each disc replaced by the regular
//! polygon of [`SIDES`] vertices circumscribed about it, so a path along the polygon's edges
//! keeps out of the disc: vertices at radius R / cos(π/SIDES) (times 1.01).
//!
//! Vertices inside another disc are dropped; an edge is kept when the segment misses every
//! disc. A start or goal within a disc's polygon gets two vertices of its own on the polygon's
//! circle, either side of its bearing. The start may itself be inside a disc (the safety layer
//! lets a robot come to d_s, closer than the planning radius): its edges ignore the discs it
//! is in, which lets it leave them. Dijkstra on the dense graph ([`Router`], whose buffers are
//! reused); for a handful of discs (what the sensor sees within d_l) this is tens of
//! microseconds, and it runs only while the straight line is blocked.

use crate::safe_slot::Disc;
use nalgebra::Vector2;

/// Vertices of the polygon that stands in for each disc.
pub const SIDES: usize = 16;

/// The point of the segment a→b nearest to `p`.
fn nearest_on_segment(a: Vector2<f64>, b: Vector2<f64>, p: Vector2<f64>) -> Vector2<f64> {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let s = if len2 > 0.0 { ((p - a).dot(&ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
    a + ab * s
}

/// Whether the segment a→b passes closer than its radius to the centre of `d`.
pub fn segment_hits(a: Vector2<f64>, b: Vector2<f64>, d: &Disc) -> bool {
    (nearest_on_segment(a, b, d.centre) - d.centre).norm() < d.radius
}

/// The point of the polyline `path` nearest to `p` (the first of equally near ones); `None`
/// for a path of fewer than two points.
pub fn nearest_on(path: &[Vector2<f64>], p: Vector2<f64>) -> Option<Vector2<f64>> {
    path.windows(2)
        .map(|w| nearest_on_segment(w[0], w[1], p))
        .min_by(|a, b| (a - p).norm_squared().total_cmp(&(b - p).norm_squared()))
}

fn inside(p: Vector2<f64>, d: &Disc) -> bool {
    (p - d.centre).norm() < d.radius
}

/// Whether the segment a→b, from `a` inside `d`, leaves it: it does not first come closer
/// to the centre. (Counting any segment from inside a disc as clear sent a robot at d_s from
/// another straight at it, where the safety layer held it for good.)
fn leaves(a: Vector2<f64>, b: Vector2<f64>, d: &Disc) -> bool {
    (d.centre - a).dot(&(b - a)) <= 0.0
}

/// Whether the straight line from `a` to `b` is clear of every disc (a disc that contains
/// `a` counts only if the line goes deeper into it: a robot may leave the disc it is in).
pub fn clear(a: Vector2<f64>, b: Vector2<f64>, discs: &[Disc]) -> bool {
    discs.iter().all(|d| if inside(a, d) { leaves(a, b, d) } else { !segment_hits(a, b, d) })
}

/// The point `d` (m) along the polyline `path` from its start (its end if it is shorter).
pub fn advance(path: &[Vector2<f64>], d: f64) -> Vector2<f64> {
    let mut left = d;
    for w in path.windows(2) {
        let seg = (w[1] - w[0]).norm();
        if seg >= left {
            return w[0] + (w[1] - w[0]) * (left / seg.max(1e-12));
        }
        left -= seg;
    }
    path.last().copied().unwrap_or_else(Vector2::zeros)
}

/// The shortest-way search with its buffers, kept from call to call so the 100 Hz loop does
/// not allocate once they have grown to the size the discs need.
#[derive(Debug, Clone, Default)]
pub struct Router {
    nodes: Vec<Vector2<f64>>,
    dist: Vec<f64>,
    prev: Vec<usize>,
    done: Vec<bool>,
    path: Vec<Vector2<f64>>,
}

impl Router {
    /// The way found by the last [`Self::shortest`] (start first, goal last).
    pub fn path(&self) -> &[Vector2<f64>] {
        &self.path
    }

    /// A shortest path from `start` to `goal` round the discs (then [`Self::path`]); its
    /// length, or `None` when the discs close the goal off.
    pub fn shortest(&mut self, start: Vector2<f64>, goal: Vector2<f64>, discs: &[Disc]) -> Option<f64> {
        let Self { nodes, dist, prev, done, path } = self;
        path.clear();
        if clear(start, goal, discs) {
            path.extend([start, goal]);
            return Some((goal - start).norm());
        }
        // Nodes: 0 = start, 1 = goal, then the polygon vertices outside every disc.
        nodes.clear();
        nodes.extend([start, goal]);
        let scale = 1.01 / (std::f64::consts::PI / SIDES as f64).cos();
        let corner = 0.5 * (1.0 / scale).acos();
        let outside = |v: &Vector2<f64>| !discs.iter().any(|e| inside(*v, e));
        for d in discs {
            let at = |a: f64| d.centre + d.radius * scale * Vector2::new(a.cos(), a.sin());
            nodes.extend((0..SIDES).map(|j| at(std::f64::consts::TAU * j as f64 / SIDES as f64)).filter(outside));
            // An end within the polygon: two vertices either side of its bearing, half the
            // angle at which the polygon's radius sees the disc, so the edges between them and
            // on to the polygon's miss the disc. Where two discs nearly touch, the polygons'
            // vertices near the gap are inside the other disc and dropped, and a robot in the
            // gap found its way only round the far side of a disc, or none, until it had moved
            // on a few cm: in a gap of 1.41 m between obstacle centres (sweep seed 19720, field
            // 88) f2 swung from −4.5 to +4.5 m/s within 0.3 s and ended up 3.3 m from its point.
            for end in [start, goal] {
                let r = end - d.centre;
                if r.norm() < d.radius * scale && r.norm() > 1e-9 {
                    let bearing = r.y.atan2(r.x);
                    nodes.extend([at(bearing - corner), at(bearing + corner)].into_iter().filter(outside));
                }
            }
        }
        let n = nodes.len();
        let nodes = &*nodes;
        let edge = |i: usize, j: usize| -> bool {
            let (a, b) = (nodes[i], nodes[j]);
            discs.iter().all(|d| {
                // The start's edges may leave the discs it is in (not go deeper); the goal's
                // may enter the discs it is in (a tracked point still catching up with its
                // pushed-out slot), but no deeper than the goal: a goal on the far side of a
                // disc, a hair inside it, let an edge run straight through the disc.
                let other = |end: usize| {
                    if i == end {
                        Some(b)
                    } else if j == end {
                        Some(a)
                    } else {
                        None
                    }
                };
                match (other(0), other(1)) {
                    (Some(o), _) if inside(start, d) => leaves(start, o, d),
                    (_, Some(o)) if inside(goal, d) => leaves(goal, o, d),
                    _ => !segment_hits(a, b, d),
                }
            })
        };
        dist.clear();
        dist.resize(n, f64::INFINITY);
        prev.clear();
        prev.resize(n, usize::MAX);
        done.clear();
        done.resize(n, false);
        dist[0] = 0.0;
        loop {
            let u =
                (0..n).filter(|i| !done[*i] && dist[*i].is_finite()).min_by(|a, b| dist[*a].total_cmp(&dist[*b]))?;
            if u == 1 {
                break;
            }
            done[u] = true;
            for v in 0..n {
                if done[v] || v == u {
                    continue;
                }
                let w = dist[u] + (nodes[v] - nodes[u]).norm();
                if w < dist[v] && edge(u, v) {
                    dist[v] = w;
                    prev[v] = u;
                }
            }
        }
        let mut i = 1;
        while i != usize::MAX {
            path.push(nodes[i]);
            i = prev[i];
        }
        path.reverse();
        Some(dist[1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disc(x: f64, y: f64, r: f64) -> Disc {
        Disc { centre: Vector2::new(x, y), radius: r }
    }

    fn path_is_clear(path: &[Vector2<f64>], discs: &[Disc]) -> bool {
        path.windows(2).all(|w| discs.iter().all(|d| !segment_hits(w[0], w[1], d)))
    }

    #[test]
    fn the_nearest_point_of_a_path() {
        let path = [Vector2::new(0.0, 0.0), Vector2::new(2.0, 0.0), Vector2::new(2.0, 2.0)];
        // Beside the first leg, beyond the corner, past the end.
        assert_eq!(nearest_on(&path, Vector2::new(1.0, -0.5)), Some(Vector2::new(1.0, 0.0)));
        assert_eq!(nearest_on(&path, Vector2::new(3.0, -1.0)), Some(Vector2::new(2.0, 0.0)));
        assert_eq!(nearest_on(&path, Vector2::new(1.5, 3.0)), Some(Vector2::new(2.0, 2.0)));
        assert_eq!(nearest_on(&path, Vector2::new(2.5, 1.0)), Some(Vector2::new(2.0, 1.0)));
        assert_eq!(nearest_on(&path[..1], Vector2::zeros()), None);
    }

    #[test]
    fn straight_when_nothing_is_in_the_way() {
        let mut r = Router::default();
        let l = r.shortest(Vector2::zeros(), Vector2::new(3.0, 4.0), &[disc(10.0, 0.0, 1.0)]).unwrap();
        assert!((l - 5.0).abs() < 1e-12);
        assert_eq!(r.path().len(), 2);
    }

    #[test]
    fn round_one_disc_close_to_the_true_shortest_length() {
        // From (−3, 0) to (3, 0) round the unit disc at the origin: two tangents of length
        // √8 and the arc between the tangent points (2·(π/2 − acos(1/3))).
        let d = [disc(0.0, 0.0, 1.0)];
        let mut r = Router::default();
        let l = r.shortest(Vector2::new(-3.0, 0.0), Vector2::new(3.0, 0.0), &d).unwrap();
        let exact = 2.0 * 8f64.sqrt() + 2.0 * (std::f64::consts::FRAC_PI_2 - (1.0f64 / 3.0).acos());
        assert!(l >= exact - 1e-9 && l < exact * 1.03, "{l} against {exact}");
        assert!(path_is_clear(r.path(), &d));
    }

    #[test]
    fn round_a_pair_too_close_to_pass_between() {
        // The random field that trapped a follower: two discs of radius 0.9 whose centres are
        // 1.15 m apart, the robot on one side of the gap, the goal on the other.
        let d = [disc(11.585, 7.696, 0.9), disc(11.096, 6.649, 0.9)];
        let (s, g) = (Vector2::new(10.44, 7.57), Vector2::new(12.6, 7.0));
        let mut r = Router::default();
        let l = r.shortest(s, g, &d).unwrap();
        assert!(r.path().len() > 2 && l > (g - s).norm());
        assert!(path_is_clear(r.path(), &d));
        // It does not go through the gap: no path point between the centres.
        let mid = (d[0].centre + d[1].centre) / 2.0;
        assert!(r.path().iter().all(|q| (q - mid).norm() > 0.5));
    }

    #[test]
    fn a_start_inside_a_disc_may_leave_it() {
        let d = [disc(0.0, 0.0, 1.0), disc(0.0, 3.0, 1.0)];
        let mut r = Router::default();
        assert!(r.shortest(Vector2::new(0.0, 0.8), Vector2::new(0.0, 6.0), &d).is_some());
        assert_eq!(r.path()[0], Vector2::new(0.0, 0.8));
    }

    #[test]
    fn a_start_inside_a_disc_does_not_go_deeper() {
        // Field 157 of seed 7: a follower at d_s = 0.6 from another, inside its disc of 0.8,
        // its goal beyond it. The straight line runs at the other robot's centre: not clear;
        // the way found leaves the disc first and goes round.
        let d = [disc(8.47, 8.45, 0.8)];
        let (s, g) = (Vector2::new(8.10, 7.98), Vector2::new(13.78, 9.86));
        assert!(!clear(s, g, &d));
        let mut r = Router::default();
        r.shortest(s, g, &d).unwrap();
        let first = r.path()[1] - s;
        assert!((d[0].centre - s).dot(&first) <= 0.0, "{:?}", r.path());
        assert!(r.path()[1..].windows(2).all(|w| !segment_hits(w[0], w[1], &d[0])));
        // Straight away from the centre is clear.
        assert!(clear(s, s + (s - d[0].centre), &d));
    }

    #[test]
    fn a_start_in_the_gap_of_two_discs_goes_through_it() {
        // Two discs 1 cm apart; the start in the gap, 1.5 cm outside the first and 2 mm inside
        // the second (the safety layer lets a robot come to d_s, inside the planning radius);
        // the goal beyond the gap. The polygons' vertices near the gap are inside the other
        // disc and dropped, and the start's edges to the others go deeper into the second
        // disc or cut the first. Without vertices either side of the start's bearing the way
        // went round the far side of the first disc, 4.69 m against 2.22 m, and from 1 cm
        // further in there was none.
        let d = [disc(0.0, 0.0, 0.7), disc(1.41, 0.0, 0.7)];
        let at = |r: f64, a: f64| Vector2::new(r * a.cos(), r * a.sin());
        let (s, g) = (at(0.715, 0.063), Vector2::new(0.7, -2.0));
        assert!(!clear(s, g, &d) && inside(s, &d[1]) && !inside(s, &d[0]));
        let mut r = Router::default();
        let l = r.shortest(s, g, &d).unwrap();
        assert!(l < 2.25, "{l}: {:?}", r.path());
        assert!(leaves(s, r.path()[1], &d[1]) && !segment_hits(s, r.path()[1], &d[0]));
        assert!(path_is_clear(&r.path()[1..], &d));
        assert!(r.shortest(at(0.705, 0.016), g, &d).is_some());
    }

    #[test]
    fn none_when_the_goal_is_walled_in() {
        // A ring of overlapping discs round the goal.
        let ring: Vec<Disc> = (0..12)
            .map(|j| {
                let a = std::f64::consts::TAU * f64::from(j) / 12.0;
                disc(3.0 * a.cos(), 3.0 * a.sin(), 1.0)
            })
            .collect();
        let mut r = Router::default();
        assert!(r.shortest(Vector2::new(10.0, 0.0), Vector2::zeros(), &ring).is_none());
    }
}

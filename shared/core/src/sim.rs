//! The in-process simulator: plant, sensor, leader and followers in one loop, in the order the
//! processes run them in lockstep (measure → scan → leader → followers → integrate).

use crate::controllers::{FollowerController, LeaderController, LeaderOutput};
use crate::model::{Command, Pose};
use crate::plant::Plant;
use crate::record::{CSV_HEADER, Metrics, Row, Summary, write_row};
use crate::scenario::Scenario;
use crate::sensor::{ObstacleReading, scan};
use nalgebra::Vector2;
use std::io::{self, Write};

/// One whole-system simulation of a scenario.
#[derive(Debug, Clone)]
pub struct Simulation {
    scenario: Scenario,
    plant: Plant,
    leader: LeaderController,
    followers: Vec<FollowerController>,
    obstacles: Vec<Vector2<f64>>,
    k: u64,
    z: Vec<Pose>,
    truth: Vec<Pose>,
    scans: Vec<Vec<ObstacleReading>>,
    others: Vec<Vector2<f64>>,
    rows: Vec<Row>,
    /// The points every robot tracked at the tick before (the plant's measurement carries the
    /// same): the rows' `desired`.
    tracked: Vec<Vector2<f64>>,
    commands: Vec<Command>,
}

/// What one tick produced.
#[derive(Debug, Clone)]
pub struct Tick<'a> {
    /// Tick index k.
    pub k: u64,
    /// Its time (s).
    pub t: f64,
    /// One row per robot (leader, f1, …).
    pub rows: &'a [Row],
    /// The leader's output (message, events, correction).
    pub leader: &'a LeaderOutput,
    /// Whether any follower fell back to the last good gain.
    pub follower_fallbacks: usize,
}

impl Simulation {
    /// A simulation at t = 0.
    pub fn new(scenario: &Scenario) -> Self {
        let n = scenario.followers.len() + 1;
        Self {
            plant: Plant::new(scenario),
            leader: LeaderController::new(scenario),
            followers: (0..scenario.followers.len()).map(|i| FollowerController::new(scenario, i)).collect(),
            obstacles: scenario.obstacle_points(),
            scenario: scenario.clone(),
            k: 0,
            z: Vec::with_capacity(n),
            truth: Vec::with_capacity(n),
            scans: vec![Vec::new(); n],
            others: Vec::with_capacity(n),
            rows: Vec::with_capacity(n),
            tracked: Vec::with_capacity(n),
            commands: Vec::with_capacity(n),
        }
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Whether every tick 0..=N has run.
    pub fn done(&self) -> bool {
        self.k > self.scenario.ticks()
    }

    /// Runs tick k: measure, scan, leader, followers, record, then integrate to k+1.
    pub fn step(&mut self) -> Tick<'_> {
        let k = self.k;
        self.plant.measure(&mut self.z);
        self.truth.clear();
        self.truth.extend_from_slice(self.plant.states());
        let truth = &self.truth;
        // Every robot's scan (the leader's for IOAA, each one's own for the safety layer).
        for (s, out) in truth.iter().zip(&mut self.scans) {
            scan(s, &self.obstacles, self.scenario.ioaa.d_l, out);
        }
        let z = &self.z;
        let others = &mut self.others;
        let others_of = |i: usize, out: &mut Vec<Vector2<f64>>| {
            out.clear();
            out.extend(z.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, p)| p.xy()));
        };
        others_of(0, others);
        // The points the robots tracked with the commands applied from k−1 to k (the plant's
        // measurement carries the same): the leader gets the followers', each follower the
        // others'.
        self.tracked.clear();
        self.tracked.extend(self.rows.iter().map(|r| r.desired));
        if self.tracked.len() > 1 {
            self.leader.set_tracked(self.tracked[1..].iter().copied());
        }
        let lo = self.leader.step(k, &z[0], &self.scans[0], others);
        self.rows.clear();
        self.commands.clear();
        self.rows.push(Row {
            truth: truth[0],
            estimate: lo.msg.estimate,
            desired: lo.reference,
            command: lo.msg.u,
            l: 0.0,
            phi: 0.0,
        });
        self.commands.push(lo.msg.u);
        let mut fallbacks = 0;
        for (i, f) in self.followers.iter_mut().enumerate() {
            others_of(i + 1, others);
            let tracked = self.tracked.iter().enumerate().filter(|(j, _)| *j != i + 1);
            f.set_others_tracked(tracked.map(|(_, p)| (*p, false)));
            let out = f.step(&z[i + 1], &lo.msg.view(i), &self.scans[i + 1], others);
            fallbacks += usize::from(out.gain_fallback);
            self.rows.push(Row {
                truth: truth[i + 1],
                estimate: out.estimate,
                desired: out.desired,
                command: out.u,
                l: out.slot.l,
                phi: out.slot.phi,
            });
            self.commands.push(out.u);
        }
        self.plant.integrate(&self.commands);
        self.k += 1;
        Tick { k, t: self.scenario.time(k), rows: &self.rows, leader: lo, follower_fallbacks: fallbacks }
    }

    /// Runs the whole scenario, writing `trajectory.csv` rows to `csv` and returning the
    /// summary. `progress` is called after every tick with (k, N).
    pub fn run<W: Write>(mut self, csv: &mut W, mut progress: impl FnMut(u64, u64)) -> io::Result<Summary> {
        let start = std::time::Instant::now();
        let names = self.scenario.robot_names();
        let total = self.scenario.ticks();
        let mut metrics = Metrics::new(&self.scenario);
        writeln!(csv, "{CSV_HEADER}")?;
        while !self.done() {
            let tick = self.step();
            for (name, row) in names.iter().zip(tick.rows) {
                write_row(csv, tick.t, name, row)?;
            }
            metrics.add_tick(tick.t, tick.rows);
            metrics.add_events(tick.t, &tick.leader.events);
            if let Some(c) = &tick.leader.correction {
                metrics.add_correction(tick.t, c.du, &c.lambda);
            }
            for _ in 0..(usize::from(tick.leader.gain_fallback) + tick.follower_fallbacks) {
                metrics.add_gain_fallback();
            }
            let k = tick.k;
            progress(k, total);
        }
        csv.flush()?;
        Ok(metrics.finish(start.elapsed().as_secs_f64()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ioaa::{EventKind, IoaaMode, Part};
    use crate::record::Summary;

    fn run(name: &str, set: &[&str]) -> (Summary, Vec<u8>) {
        let o: Vec<String> = set.iter().map(|s| s.to_string()).collect();
        let s = Scenario::load(name, &o).unwrap_or_else(|e| panic!("{e}"));
        let mut csv = Vec::new();
        let summary = Simulation::new(&s).run(&mut csv, |_, _| {}).unwrap_or_else(|e| panic!("{e}"));
        (summary, csv)
    }

    fn robot<'a>(s: &'a Summary, name: &str) -> &'a crate::record::RobotSummary {
        &s.robots.0.iter().find(|(n, _)| n == name).unwrap_or_else(|| panic!("no {name}")).1
    }

    #[test]
    fn part1_noise_free_converges() {
        let (s, csv) = run("paper-part1", &[]);
        assert_eq!(s.ticks, 3001);
        let lines = csv.split(|b| *b == b'\n').filter(|l| !l.is_empty()).count();
        assert_eq!(lines, 1 + 3 * 3001);
        for f in ["f1", "f2"] {
            assert!(robot(&s, f).final_deviation < 0.01, "{f}: {:?}", robot(&s, f));
            assert!(robot(&s, f).settle_time.is_some());
        }
    }

    /// A 40 s paper-part1 run (filter mode) with the obstacles at `positions`, as `formation
    /// sweep` runs a field: `"{position=[x,y]},…"`.
    fn part1_field(positions: &str) -> Summary {
        run("paper-part1", &["duration=40", &format!("obstacles=[{positions}]")]).0
    }

    /// [`part1_field`] with measurement noise on (as `formation sweep --noise`).
    fn part1_noise_field(positions: &str) -> Summary {
        run("paper-part1", &["duration=40", "noise.enabled=true", &format!("obstacles=[{positions}]")]).0
    }

    /// A 40 s run of an eight-follower wedge on the branch-b1 path with noise (as `formation
    /// sweep --scenario branch-b1 --wedge 8 --noise`) among the obstacles at `positions`.
    fn wedge_noise_field(positions: &str) -> Summary {
        wedge_field_with("noise.enabled=true", positions)
    }

    /// [`wedge_noise_field`] without noise (as `formation sweep --scenario branch-b1 --wedge 8`).
    fn wedge_field(positions: &str) -> Summary {
        wedge_field_with("noise.enabled=false", positions)
    }

    /// The wedge run of [`wedge_noise_field`] with `noise` set.
    fn wedge_field_with(noise: &str, positions: &str) -> Summary {
        let set = ["duration=40".into(), noise.into(), format!("obstacles=[{positions}]")];
        let s = Scenario::load("branch-b1", &set).and_then(|s| s.with_wedge(8)).unwrap_or_else(|e| panic!("{e}"));
        Simulation::new(&s).run(&mut std::io::sink(), |_, _| {}).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Every robot kept d_s from every obstacle and robot and ended within 0.05 m of its slot;
    /// every follower (and the leader too if `leader`) was never 5 m or more from it.
    fn assert_kept_clear_and_back(s: &Summary, leader: bool) {
        for (name, r) in &s.robots.0 {
            for m in &r.min_obstacle_distance {
                assert!(m.distance >= 0.6, "{name} came {} m close at {} s", m.distance, m.t);
            }
            assert!(r.final_deviation < 0.05, "{name}: {r:?}");
            if leader || name != "leader" {
                assert!(r.max_deviation < 5.0, "{name}: {r:?}");
            }
        }
        assert!(s.min_robot_distance.as_ref().is_some_and(|p| p.distance >= 0.6), "{:?}", s.min_robot_distance);
    }

    /// No follower was ever `limit` (m) or more from the point it tracked.
    fn assert_followers_within(s: &Summary, limit: f64) {
        for (name, r) in s.robots.0.iter().filter(|(name, _)| name != "leader") {
            assert!(r.max_deviation < limit, "{name}: {r:?}");
        }
    }

    #[test]
    fn follower_left_behind_by_obstacles_comes_back() {
        // The field of issue 12: with the paper-part1 path and these three obstacles the
        // follower f2 ended 29 m from its slot (it looped near (−5, 3)) and the leader detoured
        // 5 m. Now every robot keeps d_s and every follower ends within 0.05 m of its slot.
        let s = part1_field("{position=[4.672,4.189]},{position=[6.147,4.553]},{position=[10.969,10.854]}");
        assert_kept_clear_and_back(&s, false);
        assert!(robot(&s, "leader").max_deviation < 1.5, "{:?}", robot(&s, "leader"));
    }

    #[test]
    fn follower_goes_round_a_pair_of_obstacles_too_close_to_pass_between() {
        // A random field (sweep seed 7, field 12): f2's slot lay beyond two obstacles 1.15 m
        // apart; it drove into the gap and the safety layer held it there, still 4.3 m from
        // its slot at the end (17.8 m at worst). The route round the pair brings it back.
        let s = part1_field("{position=[11.585,7.696]},{position=[11.766,10.309]},{position=[11.096,6.649]}");
        assert_kept_clear_and_back(&s, true);
    }

    #[test]
    fn a_leader_boxed_in_by_a_cluster_goes_round_it_to_its_reference() {
        // Sweep seed 91, field 106: three overlapping obstacles across the path. The leader,
        // held by the safety layer against them, stood there for the last 10 s, its reference
        // 12 m on and f2 0.59 m from its slot at the end. The way round brings all back.
        let s = part1_field("{position=[15.709,13.236]},{position=[17.390,13.449]},{position=[16.529,13.042]}");
        assert_kept_clear_and_back(&s, true);
    }

    #[test]
    fn a_leader_held_short_of_its_reference_goes_round() {
        // Wedge + noise sweep seed 59595, field 26: the leader, held against an obstacle 0.5-3 m
        // from its reference (short of LEADER_ROUTE_FROM), stood there for 17 s and its
        // followers were not back at the end. Held still for LEADER_STUCK_AFTER, it goes round.
        let summary = wedge_noise_field(
            "{position=[1.1007401506221948,22.208262877413034]},\
             {position=[2.8915447020110996,21.737427494398965]},\
             {position=[2.816011712298781,11.980339968209456]}",
        );
        assert_kept_clear_and_back(&summary, false);
        assert!(robot(&summary, "leader").max_deviation < 1.5, "{:?}", robot(&summary, "leader"));
    }

    #[test]
    fn the_leader_makes_way_for_the_follower_it_waits_for() {
        // Sweep seed 424242 with noise, field 79: the formation stopped for f2, which had to
        // pass the first obstacle on the side where the leader stood waiting, 0.6 m from it;
        // f2 stood 2.5-2.8 m from the point it tracked for the last 15 s. The leader makes way.
        let s = part1_noise_field(
            "{position=[14.6902325131698,12.142239512366277]},\
             {position=[19.623574000979726,13.208112896428732]},\
             {position=[13.39838542281734,11.575202821290748]}",
        );
        assert_kept_clear_and_back(&s, false);
    }

    #[test]
    fn a_follower_makes_way_for_the_follower_the_formation_waits_for() {
        // Sweep seed 76717, field 39: f2 had to pass between the obstacle at (10.19, 9.35) and
        // f1, which kept to its slot 0.6 m from f2 and in the way f2 had to take; the formation
        // stopped for f2, f1 waited with it, and f2 stood 2.6 m from the point it tracked for
        // the last 20 s (the field's RMS 1.50 m). f1 makes way.
        let s = part1_field(
            "{position=[10.454936832763307,7.667584828590498]},\
             {position=[18.606415379510583,15.754704886964968]},\
             {position=[10.185747710514313,9.349177628124956]}",
        );
        assert_kept_clear_and_back(&s, false);
    }

    #[test]
    fn a_follower_beside_its_still_point_moves_to_it() {
        // Sweep seed 345328, field 57: the formation stopped for f1, 2.7 m from its point
        // behind the obstacle at (13.80, 10.39); f2, making way for it, stood 0.76 m beside the
        // point it aimed at, facing along the still reference (an equilibrium of the tracking
        // law at v_r = 0) and in f1's way, from 21 to 35 s. Pursuit of a still point moves f2
        // and f1 passes: every robot is back within 0.05 m of its point before 30 s.
        let s = part1_field(
            "{position=[10.64580727694346,10.078391394465582]},\
             {position=[12.676555031500895,9.923426856591918]},\
             {position=[13.799241964699993,10.387468308684564]}",
        );
        assert_kept_clear_and_back(&s, false);
        for (name, r) in &s.robots.0 {
            assert!(r.settle_time.is_some_and(|t| t < 30.0), "{name}: {r:?}");
        }
    }

    #[test]
    fn a_follower_in_formation_makes_way_while_the_formation_still_moves() {
        // Wedge + noise sweep seed 47004, field 60: f3, in the pocket between three obstacles
        // while the point it tracked slid round the west side of the one at (1.23, 11.66),
        // stood 1.1-1.7 m from that point behind f5, in formation 0.72 m away in the pocket's
        // mouth, for 2 s while the formation still moved at σ = 0.6-0.9 (followers made way
        // only below 0.6, and for the follower farthest from its point); then it went round the
        // east side at 5 m/s, 3.07 m from its point. Followers make way at any pace for the
        // held follower whose way they stand in: every follower stays within 3 m of its point.
        let summary = wedge_noise_field(
            "{position=[3.032975071240183,11.852537630734107]},\
             {position=[2.208658313782309,12.448931732917636]},\
             {position=[1.2307196268047074,11.655430107666273]}",
        );
        assert_kept_clear_and_back(&summary, false);
        assert_followers_within(&summary, 3.0);
    }

    #[test]
    fn two_followers_in_each_others_way_let_the_one_farther_back_go_first() {
        // Two-follower sweep seed 298914, field 148: the leader backed up beside a wall of three
        // overlapping obstacles; f2's point slid round the far side of the wall while f2 stood
        // at its north-east end, 0.6 m from f1, whose own point lay 1.0-1.1 m off beyond f2.
        // f1 made way by moving the point it aimed at, which hardly moved f1 (not at that
        // point): 0.58 to 0.74 m from f2's way in 1.5 s; then f2 went round at 5 m/s, 3.38 m
        // from its point. f1 stands aside for f2, held farther back.
        let s = part1_field(
            "{position=[13.300970832651977,12.854366945098182]},\
             {position=[13.837244093120553,11.653427967127447]},\
             {position=[14.085205729601043,10.619661738869395]}",
        );
        assert_kept_clear_and_back(&s, false);
        assert_followers_within(&s, 3.0);
    }

    #[test]
    fn a_follower_does_not_stand_aside_for_good_for_one_held_by_something_else() {
        // Two-follower sweep seed 67006 with noise, field 156: f2 was held, 2.5 m from its
        // point, by a leader boxed in among three obstacles; f1, standing aside for f2 with no
        // bound, stood for the last 14 s in the leader's way, and at the end f2 was 2.45 m from
        // its point and the leader 3.47 m from its reference. f1 stops standing when f2 does
        // not come (STAND_ASIDE_PATIENCE or STAND_ASIDE_SLACK: either alone ends it here).
        let s = part1_noise_field(
            "{position=[16.02322013001972,14.602074483231384]},\
             {position=[16.853958129595558,13.292511232614727]},\
             {position=[14.88864712316405,14.727275094504146]}",
        );
        assert_kept_clear_and_back(&s, false);
        assert_followers_within(&s, 3.0);
    }

    #[test]
    fn a_follower_does_not_stand_aside_for_one_whose_point_goes_away() {
        // Wedge sweep seed 744617, field 38 (a seed run only after the patience of standing
        // aside was written): f1, 1.3 m from its point in the gap of three obstacles, stood
        // aside for f2 while f2's point went away (its way 1.9 → 3.0 m in 2 s); then, released,
        // f1 stood where standing had put it, and both stood to the end, f2 3.56 m from its
        // point. f1 stops standing once f2's way is STAND_ASIDE_SLACK longer.
        let s = wedge_field(
            "{position=[0.8245021555168011,12.995600000000193]},\
             {position=[2.5296658491429085,12.535000000000181]},\
             {position=[2.388176269875926,13.162200000000198]}",
        );
        assert_kept_clear_and_back(&s, false);
        assert_followers_within(&s, 3.0);
    }

    #[test]
    fn two_followers_each_in_the_others_way_do_not_wait_for_each_other_for_good() {
        // Two-follower sweep seed 944754 with noise, field 190 (a seed run only after stand
        // aside was written): both followers came round the east side of three obstacles, f1
        // (2.9 m from its point, to the north-west) south of f2 (2.1 m from its point, to the
        // west), each one's way round through the other. Neither was in formation, so neither
        // made way; the formation stopped for them and they stood, the safety layer holding
        // each short of the other, from 20 s to the end: f1 3.43 m from its point at 40 s.
        // f2, held less far back, stands aside for f1, and both are back.
        let s = part1_noise_field(
            "{position=[13.448101169301626,9.83817261015775]},\
             {position=[12.564849541415816,10.783180484630751]},\
             {position=[10.896065504066385,9.881403653647835]}",
        );
        assert_kept_clear_and_back(&s, false);
        assert_followers_within(&s, 3.0);
    }

    #[test]
    fn part2_recovers_after_the_switch() {
        let (s, _) = run("paper-part2", &[]);
        assert_eq!(s.corrective.len(), 1);
        assert_eq!(s.corrective[0].t, 14.0);
        assert!((s.corrective[0].du[1] - 0.545613).abs() < 1e-6);
        for f in ["f1", "f2"] {
            let r = robot(&s, f);
            assert!(r.settle_time.is_some_and(|t| t > 14.0), "{f} settles after the switch: {r:?}");
            assert!(r.final_deviation < 0.01, "{f}: {r:?}");
        }
    }

    #[test]
    fn noisy_runs_are_reproducible_and_seed_dependent() {
        let (_, a) = run("paper-part1", &["noise.enabled=true", "duration=3"]);
        let (_, b) = run("paper-part1", &["noise.enabled=true", "duration=3"]);
        let (_, c) = run("paper-part1", &["noise.enabled=true", "duration=3", "noise.seed=2"]);
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn csv_floats_read_back_exactly() {
        let (_, csv) = run("paper-part3", &["duration=1"]);
        let text = String::from_utf8(csv).unwrap_or_default();
        for line in text.lines().skip(1) {
            for field in line.split(',').filter(|f| !f.starts_with(['l', 'f'])) {
                let v: f64 = field.parse().unwrap_or_else(|_| panic!("{field}"));
                assert_eq!(v.to_string(), field);
            }
        }
    }

    fn branch(name: &str, part: Part, flag: u8) {
        // IOAA as published (the safety layer off).
        let (s, _) = run(name, &["safety.mode=paper"]);
        let fired =
            s.ioaa_events.iter().any(|e| e.kind == EventKind::Detected && e.part == part && e.decision.has(flag));
        assert!(fired, "{name}: expected part {part:?} with {}: {:#?}", IoaaMode(flag), s.ioaa_events);
        for (robot, r) in &s.robots.0 {
            for (j, m) in r.min_obstacle_distance.iter().enumerate() {
                assert!(
                    m.distance >= s.clearance_required,
                    "{name}: {robot} came {:.4} m from obstacle {j} at t = {}",
                    m.distance,
                    m.t
                );
            }
        }
        for f in ["f1", "f2"] {
            assert!(robot(&s, f).final_deviation < 0.01, "{name}: {f} back in formation");
        }
    }

    #[test]
    fn branch_b1_raises_phi1() {
        branch("branch-b1", Part::Two, IoaaMode::RAISE_LEFT);
    }

    #[test]
    fn branch_b2_lowers_phi2() {
        branch("branch-b2", Part::Three, IoaaMode::LOWER_RIGHT);
    }

    #[test]
    fn branch_b3_adjusts_both() {
        branch("branch-b3", Part::Three, IoaaMode::RAISE_LEFT | IoaaMode::LOWER_RIGHT);
        let (s, _) = run("branch-b3", &["safety.mode=paper"]);
        assert!(
            s.ioaa_events.iter().any(
                |e| e.l_d.is_some_and(|l| l >= 0.0) && e.decision.0 == IoaaMode::RAISE_LEFT | IoaaMode::LOWER_RIGHT
            )
        );
    }

    #[test]
    fn branch_b4_single_column() {
        branch("branch-b4", Part::Three, IoaaMode::SINGLE_COLUMN);
        let (s, _) = run("branch-b4", &["safety.mode=paper"]);
        assert!(s.ioaa_events.iter().any(|e| e.l_d.is_some_and(|l| l < 0.0)));
    }

    #[test]
    fn branch_b5_detour() {
        branch("branch-b5", Part::One, IoaaMode::DETOUR);
    }

    #[test]
    fn branch_b6_remark2() {
        branch("branch-b6", Part::Three, IoaaMode::REMARK2);
    }

    /// Minimum distance of any robot to any obstacle and between any two robots, recomputed
    /// from trajectory.csv.
    fn clearances(csv: &[u8], obstacles: &[(f64, f64)]) -> (f64, f64) {
        let text = String::from_utf8_lossy(csv);
        let mut by_t: std::collections::BTreeMap<String, Vec<(f64, f64)>> = Default::default();
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split(',').collect();
            let p = (f[2].parse().unwrap_or(f64::NAN), f[3].parse().unwrap_or(f64::NAN));
            by_t.entry(f[0].to_string()).or_default().push(p);
        }
        let (mut obs, mut rob) = (f64::INFINITY, f64::INFINITY);
        for ps in by_t.values() {
            for (i, p) in ps.iter().enumerate() {
                for o in obstacles {
                    obs = obs.min((p.0 - o.0).hypot(p.1 - o.1));
                }
                for q in &ps[i + 1..] {
                    rob = rob.min((p.0 - q.0).hypot(p.1 - q.1));
                }
            }
        }
        (obs, rob)
    }

    #[test]
    fn filter_keeps_d_s_in_the_paper_and_branch_scenarios() {
        for name in ["paper-part3", "branch-b1", "branch-b2", "branch-b3", "branch-b4", "branch-b5", "branch-b6"] {
            let scenario = Scenario::load(name, &[]).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(scenario.safety.mode, crate::scenario::SafetyMode::Filter, "{name}: filter is the default");
            let obstacles: Vec<(f64, f64)> =
                scenario.obstacles.iter().map(|o| (o.position[0], o.position[1])).collect();
            let (_, csv) = run(name, &[]);
            let (obs, rob) = clearances(&csv, &obstacles);
            assert!(obs >= scenario.ioaa.d_s, "{name}: a robot came {obs:.4} m from an obstacle");
            assert!(rob >= scenario.ioaa.d_s, "{name}: two robots came {rob:.4} m close");
        }
        // In paper mode part 3 is not safe (SPEC §6), so the check above can fail.
        let (_, csv) = run("paper-part3", &["safety.mode=paper"]);
        let (obs, _) = clearances(&csv, &[(5.1, 6.7), (11.5, 5.3)]);
        assert!(obs < 0.6, "paper mode: f1 passes obstacle 1 inside d_s ({obs})");
    }

    #[test]
    fn filter_changes_nothing_without_obstacles_once_formed() {
        // No obstacle: the safety layer passes every command and, once each follower is within
        // the LQR's region, the tracking law is out too, so both modes converge to the same
        // motion. (The start-up transient from the paper's initial poses, 1 m and more from the
        // slots, uses the large-error tracking law in `filter` mode.)
        let (fs, filtered) = run("paper-part1", &["safety.mode=filter"]);
        let (ps, paper) = run("paper-part1", &["safety.mode=paper"]);
        let last = |csv: &[u8]| {
            let text = String::from_utf8_lossy(csv).into_owned();
            text.lines().rev().take(3).map(str::to_string).collect::<Vec<_>>()
        };
        let (a, b) = (last(&filtered), last(&paper));
        for (ra, rb) in a.iter().zip(&b) {
            let fa: Vec<f64> = ra.split(',').skip(2).filter_map(|x| x.parse().ok()).collect();
            let fb: Vec<f64> = rb.split(',').skip(2).filter_map(|x| x.parse().ok()).collect();
            assert_eq!(fa.len(), fb.len());
            for (x, y) in fa.iter().zip(&fb) {
                assert!((x - y).abs() < 1e-6, "{ra}\n{rb}");
            }
        }
        for f in ["f1", "f2"] {
            assert!(robot(&fs, f).settle_time.is_some() && robot(&ps, f).settle_time.is_some());
        }
    }

    #[test]
    fn any_number_of_followers() {
        // Eight followers in a wedge (up to 4.7 m behind) on a gentle snake: all converge. (On
        // the paper's ω = −sin 1.1t the far slots move backwards at times, which a unicycle
        // slot cannot follow.)
        let t = crate::scenario::wedge("paper-part1", 8, 1.5);
        let s = Scenario::from_toml(
            &t,
            "wedge",
            &["duration=20".to_string(), "leader.profile.omega.amplitude=-0.3".to_string()],
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let mut csv = Vec::new();
        let sum = Simulation::new(&s).run(&mut csv, |_, _| {}).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(sum.robots.0.len(), 9);
        for (name, r) in &sum.robots.0 {
            assert!(r.final_deviation < 0.01, "{name}: {r:?}");
        }
    }

    /// Every process stalled for 80 ms (a loaded machine; the plant brakes every robot): the
    /// followers come back to their slots without an excursion. The paper's slot step with the
    /// leader's plan u_l,k+1 turned the leader's correction after the stall into a reference
    /// turn rate of 6.9 rad/s for f1 and a 0.3 m excursion over 4 s (`paper` mode keeps it).
    #[test]
    fn a_stall_of_every_process_leaves_no_excursion() {
        let excursion = |mode: &str| {
            let s = Scenario::load("paper-part1", &[format!("safety.mode={mode}")]).unwrap();
            let mut sim = Simulation::new(&s);
            for _ in 0..401 {
                sim.step();
            }
            let mut u = sim.commands.clone();
            let brake = |x: f64, step: f64| x.signum() * (x.abs() - step).max(0.0);
            for _ in 0..8 {
                for c in &mut u {
                    *c = Command::new(brake(c.x, s.limits.a_max * s.period), brake(c.y, s.limits.alpha_max * s.period));
                }
                sim.plant.integrate(&u);
                sim.k += 1;
            }
            let mut z = Vec::new();
            sim.plant.clone().measure(&mut z);
            for (i, f) in sim.followers.iter_mut().enumerate() {
                f.resume(&z[i + 1], &z[0]);
            }
            // The plant lost the leader too (3 deadlines missed) and braked it.
            sim.leader.set_braked(true);
            let mut worst: f64 = 0.0;
            while !sim.done() {
                let t = sim.step();
                worst = t.rows[1..].iter().map(Row::deviation).fold(worst, f64::max);
            }
            worst
        };
        let filter = excursion("filter");
        assert!(filter < 0.1, "filter: {filter} m");
        assert!(excursion("paper") > 0.2, "the paper's slot step no longer shows the excursion");
    }

    /// paper-part3 to 20 s; the followers' deviation RMS over the last 5 s. From tick 20 each
    /// follower misses every `every`-th tick (a realtime run on a loaded machine: the plant
    /// holds its last command and it catches up at the next, as the follower process does);
    /// at tick `arm_at` f1's soft start is armed.
    fn missing_ticks(every: Option<u64>, arm_at: Option<u64>) -> f64 {
        let s = Scenario::load("paper-part3", &["duration=20".into()]).unwrap();
        let n = s.followers.len();
        let mut sim = Simulation::new(&s);
        let obstacles = s.obstacle_points();
        let (mut z, mut scans) = (Vec::new(), vec![Vec::new(); n + 1]);
        let (mut applied, mut missed) = (vec![Command::zeros(); n + 1], vec![false; n]);
        let (mut sum, mut count) = (0.0, 0.0);
        while !sim.done() {
            let k = sim.k;
            sim.plant.measure(&mut z);
            let truth = sim.plant.states().to_vec();
            for (p, out) in truth.iter().zip(&mut scans) {
                scan(p, &obstacles, s.ioaa.d_l, out);
            }
            let others: Vec<Vector2<f64>> = z[1..].iter().map(|p| p.xy()).collect();
            let lo = sim.leader.step(k, &z[0], &scans[0], &others).clone();
            let mut commands = vec![lo.msg.u];
            for (i, f) in sim.followers.iter_mut().enumerate() {
                if every.is_some_and(|e| k >= 20 && k % e == (3 * i as u64) % e) {
                    missed[i] = true;
                    commands.push(applied[i + 1]);
                    continue;
                }
                f.set_applied(applied[i + 1], applied[0]);
                if std::mem::take(&mut missed[i]) {
                    f.catch_up(&z[i + 1], &z[0], 1, false);
                }
                if i == 0 && Some(k) == arm_at {
                    f.resume_own(&z[1]);
                }
                let others: Vec<Vector2<f64>> =
                    z.iter().enumerate().filter(|(j, _)| *j != i + 1).map(|(_, p)| p.xy()).collect();
                let out = f.step(&z[i + 1], &lo.msg.view(i), &scans[i + 1], &others);
                commands.push(out.u);
                if s.time(k) >= 15.0 {
                    sum += (truth[i + 1].xy() - out.desired).norm_squared();
                    count += 1.0;
                }
            }
            sim.plant.integrate(&commands);
            applied = commands;
            sim.k += 1;
        }
        (sum / count).sqrt()
    }

    /// Followers that miss a tick now and then (a realtime run on a loaded machine: the plant's
    /// wake-up p99 is 13-18 ms with debug builds), or whose soft start is armed while they are
    /// still closing on their slots, settle as if nothing had happened (issue 14). Before: a
    /// tick missed in 15 left the followers 4 cm off (RMS, against 0.2 cm): the leader's plan
    /// change over the gap was taken as one tick's and kinked the slots' predicted paths;
    /// resuming at every miss hid that under the soft start, whose slew limit, never let go,
    /// kept f1 weaving 1-2 m round its slot in realtime runs.
    #[test]
    fn missed_ticks_and_soft_starts_leave_the_formation_as_it_was() {
        let undisturbed = missing_ticks(None, None);
        assert!(undisturbed < 0.005, "{undisturbed}");
        // Within 2 mm of the undisturbed run, and of the 2 mm RMS a settled formation had
        // before `filter` mode's faster law closed its last centimetres (undisturbed 1.8 mm
        // then, 0.1 mm now; a tick missed in 7 gives 2.3 mm, f1 still closing the last
        // centimetre of an excursion past the obstacles at 15 s under the paper's LQR).
        let settled = undisturbed.max(0.002);
        for every in [7, 15, 30] {
            let missed = missing_ticks(Some(every), None);
            assert!(missed < settled + 0.002, "a tick missed in {every}: RMS {missed} m against {undisturbed} m");
        }
        for at in [20, 61, 150] {
            let armed = missing_ticks(None, Some(at));
            assert!(armed < undisturbed + 0.002, "armed at tick {at}: RMS {armed} m against {undisturbed} m");
        }
    }

    /// A wedge of 8 on the part-1 path with no obstacle: its rear row needs 6.9 m/s at the
    /// turns, beyond `v_max` = 5 m/s, so under the paper's timing its followers never reach
    /// their slots; `filter` mode slows the reference to the feasible rate
    /// ([`crate::pacing::feasible_rate`]) and every follower settles, no slot faster than
    /// 0.8 v_max.
    #[test]
    fn an_infeasible_wide_wedge_is_slowed_until_every_slot_is_reachable() {
        let run = |mode: &str| {
            let s = Scenario::load("paper-part1", &[format!("safety.mode={mode}"), "duration=20".into()])
                .and_then(|s| s.with_wedge(8))
                .unwrap_or_else(|e| panic!("{e}"));
            let mut sim = Simulation::new(&s);
            let (mut last, mut worst_end, mut fastest): (Option<Vec<Vector2<f64>>>, f64, f64) = (None, 0.0, 0.0);
            while !sim.done() {
                let t = sim.step();
                let slots: Vec<Vector2<f64>> = t.rows[1..].iter().map(|r| r.desired).collect();
                if let Some(l) = &last {
                    let v = l.iter().zip(&slots).map(|(a, b)| (b - a).norm() / s.period).fold(0.0, f64::max);
                    fastest = fastest.max(v);
                }
                last = Some(slots);
                if t.t >= 15.0 {
                    worst_end = t.rows[1..].iter().map(Row::deviation).fold(worst_end, f64::max);
                }
            }
            (worst_end, fastest, s.limits.v_max)
        };
        let (paper, paper_fastest, v_max) = run("paper");
        assert!(paper > 0.2 && paper_fastest > v_max, "paper: {paper} m, slots up to {paper_fastest} m/s");
        let (filter, fastest, _) = run("filter");
        assert!(filter < 0.05, "filter: a follower {filter} m from its slot in the last 5 s");
        assert!(fastest <= 0.8 * v_max + 0.05, "a slot at {fastest} m/s");
    }
}

//! The leader's and a follower's controller: what each process runs once per tick, and what the
//! in-process simulator runs for every robot. Pure: no clock, no I/O.

use crate::control::{Correction, gain_control};
use crate::ekf::Ekf;
use crate::ioaa::{Ioaa, IoaaEvent, IoaaMode, SlotState};
use crate::model::{Command, Pose, step};
use crate::pacing::{Pacing, PacingParams, feasible_rate, formation_error, held_error, most_held};
use crate::reference::{Reference, follower_reference, slot_point, through_points};
use crate::riccati::LqrSolver;
use crate::safe_slot::{Disc, SlotGuard};
use crate::safety::{Intervention, SafetyFilter, Surroundings};
use crate::scenario::{Limits, Profile, SafetyMode, Scenario};
use crate::sensor::ObstacleReading;
use crate::tracking::{Blend, KanayamaGains};
use nalgebra::{Matrix2x3, Vector2};

/// What the leader publishes to the followers every tick (SPEC §8: leader state).
#[derive(Debug, Clone, PartialEq)]
pub struct LeaderMsg {
    /// Tick k.
    pub tick: u64,
    /// The leader's measurement Q_k, which the followers' leader observers correct with.
    pub z: Pose,
    /// The leader's own estimate ŝ_l,k|k.
    pub estimate: Pose,
    /// u_l,k, the command applied from k to k+1.
    pub u: Command,
    /// u_l,k+1, the planned next input.
    pub u_next: Command,
    /// Each follower's slot as commanded (filtered l, φ, and targets).
    pub slots: Vec<SlotState>,
    /// The IOAA decision in force.
    pub mode: IoaaMode,
    /// σ, the pace of the reference along its path this tick ([`crate::pacing`]; 1 in `paper`
    /// mode): the slots' shape filters advance by σ·T a tick ([`Ioaa::step`]).
    pub pace: f64,
}

/// What one follower needs of the leader's message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderView {
    /// The leader's measurement Q_k.
    pub z: Pose,
    /// u_l,k.
    pub u: Command,
    /// u_l,k+1 (planned).
    pub u_next: Command,
    /// This follower's slot.
    pub slot: SlotState,
    /// σ ([`LeaderMsg::pace`]).
    pub pace: f64,
}

impl LeaderMsg {
    /// The view of follower `index` (0-based).
    pub fn view(&self, index: usize) -> LeaderView {
        LeaderView { z: self.z, u: self.u, u_next: self.u_next, slot: self.slots[index], pace: self.pace }
    }
}

/// What the leader computed at a tick, beyond its message.
#[derive(Debug, Clone, PartialEq)]
pub struct LeaderOutput {
    /// The message to the followers.
    pub msg: LeaderMsg,
    /// The reference point the leader tracks (x_d, y_d of the leader's CSV rows).
    pub reference: Vector2<f64>,
    /// IOAA events of this tick.
    pub events: Vec<IoaaEvent>,
    /// The corrective control applied at this tick, if any (eqs. (21)-(23)).
    pub correction: Option<Correction>,
    /// Whether the Riccati solve failed and the last good gain was used.
    pub gain_fallback: bool,
    /// What the safety layer did to the command.
    pub safety: Intervention,
}

/// Saturates a command to the scenario's limits.
#[inline]
pub fn saturate(u: Command, limits: &Limits) -> Command {
    Command::new(u.x.clamp(-limits.v_max, limits.v_max), u.y.clamp(-limits.omega_max, limits.omega_max))
}

/// Gain control with a fallback to the last good gain when the Riccati solve fails.
fn track(solver: &mut LqrSolver, est: &Pose, r: &Reference, t: f64) -> (Command, bool) {
    match gain_control(solver, est, r, t) {
        Ok((u, _)) => (u, false),
        Err(_) => {
            let k = solver.last().map_or_else(Matrix2x3::zeros, |l| l.k);
            (r.input - k * crate::model::pose_error(est, &r.pose), true)
        }
    }
}

/// `filter` mode: the share of `[limits] v_max` and `omega_max` a slot may need at most
/// ([`feasible_rate`]); the rest is the follower's to catch up with.
const FEASIBLE: f64 = 0.8;

/// The leader: gain control on its reference, corrective control at a constraint switch, IOAA.
#[derive(Debug, Clone)]
pub struct LeaderController {
    period: f64,
    profile: Profile,
    switch: Option<(u64, crate::scenario::Switch)>,
    weights: crate::control::CorrectiveWeights,
    limits: Limits,
    ekf: Ekf,
    lqr: LqrSolver,
    base: Pose,
    last_u: Option<Command>,
    last_k: Option<u64>,
    ioaa: Ioaa,
    times: TimeBase,
    safety: Option<SafetyFilter>,
    /// `filter` mode: formation feedback ([`crate::pacing`]).
    pacing: Option<Pacing>,
    /// `filter` mode: the tracking law from any error ([`crate::tracking`]), as the
    /// followers': a leader held back by the safety layer far from its reference drives back
    /// to it instead of circling under the LQR.
    recovery: Option<(Blend, KanayamaGains)>,
    /// `filter` mode: the way round the obstacles in view to a reference the straight line to
    /// which they block, and their discs (radius d_r + d_s + margin).
    way: WayRound,
    discs: Vec<Disc>,
    obstacle_radius: f64,
    /// `filter` mode: whether the leader is boxed in short of [`LEADER_ROUTE_FROM`].
    stuck: Stuck,
    /// `filter` mode: the leader's reference moved out of the way of the follower the
    /// formation waits for.
    make_way: MakeWay,
    /// κ: how far (in ticks of the profile) the reference has come; k while σ = 1.
    progress: f64,
    /// Whether the trajectory-constraint switch has happened.
    switched: bool,
    /// Followers the plant has lost (left out of the formation error).
    lost: Vec<bool>,
    /// Armed when ticks were skipped while the plant braked the leader (a restart, a stop).
    soft: SoftStart,
    /// Whether the plant is braking the leader (the measurement's lost flag).
    braked: bool,
    /// The point each follower tracked with the command applied up to this tick (its CSV
    /// `x_d, y_d`), for the pacing's stop ([`crate::pacing::stop_factor`]); empty until known.
    tracked: Vec<Vector2<f64>>,
    out: LeaderOutput,
}

/// Tick → time, as [`Scenario::time`].
#[derive(Debug, Clone, Copy, PartialEq)]
struct TimeBase {
    period: f64,
    rate: Option<f64>,
}

impl TimeBase {
    fn new(period: f64) -> Self {
        let r = 1.0 / period;
        Self { period, rate: ((r - r.round()).abs() < 1e-9).then(|| r.round()) }
    }
    /// The time of (possibly fractional) tick κ.
    fn at(&self, k: f64) -> f64 {
        match self.rate {
            Some(r) => k / r,
            None => k * self.period,
        }
    }
}

impl LeaderController {
    /// The leader of `scenario`.
    pub fn new(scenario: &Scenario) -> Self {
        let (h, n) = scenario.lqr_weights();
        let nominal = scenario.followers.iter().map(|f| crate::reference::Slot { l: f.l, phi: f.phi }).collect();
        Self {
            period: scenario.period,
            profile: scenario.leader.profile,
            switch: scenario.leader.switch.map(|s| ((s.at / scenario.period).round() as u64, s)),
            weights: scenario.corrective_weights(),
            limits: scenario.limits,
            ekf: Ekf::new(scenario.leader_estimate(), scenario.observer_noise()),
            lqr: LqrSolver::new(h, n),
            base: scenario.leader_initial(),
            last_u: None,
            last_k: None,
            ioaa: Ioaa::new(scenario.ioaa_config(), nominal),
            times: TimeBase::new(scenario.period),
            safety: scenario.safety_filter(),
            pacing: (scenario.safety.mode == SafetyMode::Filter)
                .then(|| Pacing::new(PacingParams { a_max: scenario.limits.a_max, ..PacingParams::default() })),
            recovery: (scenario.safety.mode == SafetyMode::Filter)
                .then(|| (Blend::default(), matching_gains(scenario))),
            way: WayRound::new(LEADER_ROUTE_FROM),
            discs: Vec::new(),
            obstacle_radius: scenario.ioaa.d_r + scenario.ioaa.d_s + scenario.ioaa.margin,
            stuck: Stuck::default(),
            make_way: MakeWay::new(scenario),
            progress: 0.0,
            switched: false,
            lost: vec![false; scenario.followers.len()],
            soft: SoftStart::default(),
            braked: false,
            tracked: Vec::with_capacity(scenario.followers.len()),
            out: LeaderOutput {
                msg: LeaderMsg {
                    tick: 0,
                    z: Pose::zeros(),
                    estimate: Pose::zeros(),
                    u: Command::zeros(),
                    u_next: Command::zeros(),
                    slots: Vec::with_capacity(scenario.followers.len()),
                    mode: IoaaMode::default(),
                    pace: 1.0,
                },
                reference: Vector2::zeros(),
                events: Vec::new(),
                correction: None,
                gain_fallback: false,
                safety: Intervention::None,
            },
        }
    }

    /// The profile in force at progress κ (the new one from the switch tick on).
    fn profile_at(&self, k: f64) -> &Profile {
        match &self.switch {
            Some((ks, s)) if k >= *ks as f64 => &s.profile,
            _ => &self.profile,
        }
    }

    /// Marks follower `index` (0-based) as lost by the plant or back: a lost follower does not
    /// hold the reference back.
    pub fn set_lost(&mut self, index: usize, lost: bool) {
        if let Some(l) = self.lost.get_mut(index) {
            *l = lost;
        }
    }

    /// The points the followers tracked with the commands the plant applied up to this tick
    /// (each follower's `desired`, in order: the measurement's `tracked` rows 1..), for the
    /// next [`Self::step`].
    pub fn set_tracked(&mut self, tracked: impl IntoIterator<Item = Vector2<f64>>) {
        self.tracked.clear();
        self.tracked.extend(tracked.into_iter().take(self.lost.len()));
    }

    /// σ, the reference's progress rate in force (1 in `paper` mode).
    pub fn pace(&self) -> f64 {
        self.pacing.map_or(1.0, |p| p.rate())
    }

    /// The command the plant actually applied since the last tick (it differs from the one this
    /// controller sent when the plant held or braked it): the observer predicts with it.
    pub fn set_applied(&mut self, u: Command) {
        if self.last_u.is_some() {
            self.last_u = Some(u);
        }
    }

    /// Whether the plant counts the leader as lost and brakes it (the measurement's flag):
    /// after skipped ticks the soft start is armed only then; a plant that held the last
    /// command leaves nothing to ramp.
    pub fn set_braked(&mut self, braked: bool) {
        self.braked = braked;
    }

    /// The IOAA state.
    pub fn ioaa(&self) -> &Ioaa {
        &self.ioaa
    }

    /// One tick: measurement Q_k of the leader, its obstacle scan and the other robots'
    /// measured positions in, message out (reused from tick to tick, so the loop does not
    /// allocate).
    pub fn step(&mut self, k: u64, z: &Pose, scan: &[ObstacleReading], others: &[Vector2<f64>]) -> &LeaderOutput {
        let t = self.period;
        match self.last_k {
            // Ticks were skipped (the process was stopped or late): the reference moves on
            // with time, and the observer starts again from the measurement.
            Some(last) if k > last + 1 => {
                let sigma = self.pace();
                for _ in last + 1..k {
                    let u = self.profile_at(self.progress).at(self.times.at(self.progress)) * sigma;
                    self.base = step(&self.base, &u, t);
                    self.progress += sigma;
                }
                self.ekf.restart(*z);
                if self.braked {
                    self.soft.arm();
                }
            }
            // The first tick: the reference's time is the run's.
            None => self.progress = k as f64,
            _ => {
                if let Some(u) = self.last_u {
                    self.ekf.predict(&u, t);
                    self.ekf.update(z);
                }
            }
        }
        self.last_k = Some(k);
        let est = self.ekf.s;
        // The plan as the leader knows it now: the profile in force at κ, from here on.
        let kappa = self.progress;
        let plan = *self.profile_at(kappa);
        let times = self.times;
        let sigma = match &mut self.pacing {
            Some(p) => {
                let e = formation_error(&est, self.ioaa.slots().iter().map(SlotState::slot), others, &self.lost);
                let h = held_error(self.tracked.iter().copied(), others, &self.lost);
                // The slots' inputs at the full rate, followers not lost (SPEC §1's reference).
                let (u0, u1) = (plan.at(times.at(kappa)), plan.at(times.at(kappa + 1.0)));
                let slots = self.ioaa.slots().iter().zip(&self.lost).filter(|(_, lost)| !**lost);
                let inputs = slots.map(|(s, _)| follower_reference(&self.base, &u0, &u1, &s.slot(), t).input);
                let lim = &self.limits;
                let cap = feasible_rate(
                    std::iter::once(u0).chain(inputs).map(|u| (u.x, u.y)),
                    FEASIBLE * lim.v_max,
                    FEASIBLE * lim.omega_max,
                );
                p.update(e, h, plan.v.at(times.at(kappa)), t, cap)
            }
            None => 1.0,
        };
        // u_r at κ + jσ, the reference's input j ticks on (σ = 1: the profile at k + j).
        let input = |j: u64| plan.at(times.at(kappa + j as f64 * sigma)) * sigma;
        let mut base = [self.base; 4];
        for j in 1..4 {
            base[j] = step(&base[j - 1], &input(j as u64 - 1), t);
        }
        let base0 = self.base;
        let horizon =
            (2.0 * self.ioaa.config().d_l / plan.v.at(times.at(kappa)).abs().max(0.1) / t).ceil().min(6000.0) as u64;
        // The path ahead (its geometry: at the profile's own speed).
        let events = self.ioaa.step(k, kappa, sigma, &est, scan, &mut || {
            let mut path = Vec::with_capacity(horizon as usize + 1);
            let mut p = base0;
            path.push(p);
            for j in 0..horizon {
                p = step(&p, &plan.at(times.at(kappa + j as f64)), t);
                path.push(p);
            }
            path
        });
        self.out.events.clear();
        self.out.events.extend_from_slice(events);
        let inside_turns = self.ioaa.config().clear_all;
        let raw: [f64; 4] = std::array::from_fn(|j| self.ioaa.detour_offset(kappa + j as f64 * sigma));
        let offsets = if inside_turns {
            use crate::ioaa::{TURN_APPROACH_SPEED, TURN_LOOKAHEAD, offsets_within_turns};
            // The bound is the inputs' curvature ω/v, the same at any pace σ.
            let ahead = |i: usize| input(i as u64);
            offsets_within_turns(raw, ahead, (TURN_LOOKAHEAD / t).ceil() as usize, TURN_APPROACH_SPEED * t)
        } else {
            raw
        };
        let (reference, next_input) = if offsets.iter().all(|d| *d == 0.0) {
            (Reference { pose: base[0], input: input(0) }, input(1))
        } else {
            let p: [Vector2<f64>; 4] = std::array::from_fn(|j| {
                let (s, c) = base[j].z.sin_cos();
                base[j].xy() + offsets[j] * Vector2::new(-s, c)
            });
            (through_points(p[0], p[1], p[2], t), through_points(p[1], p[2], p[3], t).input)
        };
        // At the switch tick the gain control still tracks the old plan's input (the change is
        // sudden); corrective control (eqs. (17)-(24)) enforces the new constraint.
        let mut r = reference;
        let mut correction = None;
        let switching = !self.switched && matches!(&self.switch, Some((ks, _)) if kappa >= *ks as f64);
        self.switched |= switching;
        if switching && offsets.iter().all(|d| *d == 0.0) {
            r.input = self.profile.at(times.at(kappa)) * sigma;
        }
        if self.recovery.is_some() {
            // The follower the formation waits for, from where it is to the point it tracks.
            let held = most_held(self.tracked.iter().copied(), others, &self.lost)
                .filter(|h| sigma < GIVE_WAY_BELOW && h.2 > GIVE_WAY_FROM)
                .map(|(p, d, _)| (p, d));
            let obstacles = scan.iter().map(|o| crate::sensor::world_position(&est, &o.rel));
            let shift = self.make_way.update(est.xy(), held, obstacles, t);
            r.pose.x += shift.x;
            r.pose.y += shift.y;
        }
        let (mut u, gain_fallback) = track(&mut self.lqr, &est, &r, t);
        if let Some((blend, gains)) = &self.recovery {
            let radius = self.obstacle_radius;
            self.discs.clear();
            self.discs
                .extend(scan.iter().map(|o| Disc { centre: crate::sensor::world_position(&est, &o.rel), radius }));
            let boxed =
                self.stuck.update(est.xy(), r.pose.xy(), crate::route::clear(est.xy(), r.pose.xy(), &self.discs), t);
            self.way.from = if boxed { ROUTE_FROM } else { LEADER_ROUTE_FROM };
            u = match self.way.command(&est, r.pose.xy(), r.input.x, &self.discs, gains) {
                Some((c, _)) => c,
                None => {
                    let off = (est.xy() - r.pose.xy()).norm();
                    turn_within_plan(blend.mix(&est, &r, u, gains).0, input(0).y, off)
                }
            };
        }
        if let (true, Some((_, sw))) = (switching, &self.switch) {
            if let Ok(c) = sw.constraint.correct(&est, &u, &(sw.profile.at(times.at(kappa)) * sigma), &self.weights, t)
            {
                u += c.du;
                correction = Some(c);
            }
        }
        let u = saturate(u, &self.limits);
        let u = match self.last_u {
            Some(from) => self.soft.limit(u, from, &self.limits, t),
            None => u,
        };
        let (u, safety) = match &mut self.safety {
            Some(f) => {
                // Away from its reference it steers round the followers (SafetyFilter docs).
                f.steer_round_robots(self.recovery.is_some() && (est.xy() - r.pose.xy()).norm() > ROUTE_FROM);
                f.filter(u, &Surroundings { own: *z, others, scan })
            }
            None => (u, Intervention::None),
        };
        self.base = base[1];
        self.progress += sigma;
        self.last_u = Some(u);
        let o = &mut self.out;
        o.msg.tick = k;
        o.msg.z = *z;
        o.msg.estimate = est;
        o.msg.u = u;
        o.msg.u_next = next_input;
        o.msg.slots.clear();
        o.msg.slots.extend_from_slice(self.ioaa.slots());
        o.msg.mode = self.ioaa.mode();
        o.msg.pace = sigma;
        o.reference = reference.pose.xy();
        o.correction = correction;
        o.gain_fallback = gain_fallback;
        o.safety = safety;
        &self.out
    }
}

/// `filter` mode: how much faster (rad/s) than its plan the leader may turn while it tracks
/// its reference ([`turn_within_plan`]).
const LEADER_TURN_EXCESS: f64 = 0.5;

/// `filter` mode: the leader's tracking command `u` with its turn rate held to the plan's
/// |`omega_plan`| plus [`LEADER_TURN_EXCESS`], near its reference. The leader's heading carries
/// its followers' slots: turning at ω swings a slot l away at l·ω. Its reference can ask for
/// much more than the plan where the detour moves sideways faster than the reference moves
/// forward (inside a turn, or with the reference paced nearly to a stop): there the leader
/// turned on the spot at up to its 10 rad/s limit, 2.6 rad in a second, and left a follower
/// 1.7 m behind it 3-5 m from its swinging slot (13 of the 15 fields of sweep seeds 62595 and
/// 1234567 where a follower went beyond 3 m). Held, the leader lags its reference a little for
/// a while and the slots stay where a follower can keep up. The hold fades out between
/// [`TURN_HELD_WITHIN`] and twice that from the reference (`offset`, m), and is not used while
/// the leader goes the way round a cluster of obstacles ([`WayRound`]): held at any distance, a
/// leader the safety layer had kept 2-3 m behind its reference circled it for 10 s at the held
/// rate (sweep seed 424, field 1). With [`crate::ioaa::offsets_within_turns`], on eleven
/// 200-field sweeps fields with a follower beyond 3 m went from 42 to 29 (seeds 62595, 2718,
/// 8080: 9, 8, 3 to 3, 3, 3; the formation RMS mean from 0.082, 0.088, 0.083 m to 0.071,
/// 0.073, 0.072 m). An excess of 0.5 rad/s gave 4, 5, 2 there and 1 rad/s 5, 5, 2 (held at any
/// distance); fading from 0.5 m instead of 1 m gave 5 more such fields on six seeds. That was
/// 0.25 rad/s, before the slots were laid out in the formation frame (whose own turn is
/// bounded, [`Recovery::frame`]). With the frame, 0.25 rad/s was what kept a leader that came
/// back from a detour with its heading 1.1 rad off its path from unwinding it: near its
/// reference it turned back at 0.25 rad/s for 4-5 s, overshot its path by 1 m and swung the
/// wedge with it, and 6 of 1400 wedge fields ended with a follower 5-8 cm from its slot. With
/// 0.5 rad/s, on 21 200-field sweeps (14 two-follower seeds, 7 wedge; `formation sweep --count
/// 200 --mode filter --duration 40`, seeds in the note of 2026-12-17), back to back against
/// 0.25: wedge fields not back at the end 6 → 0; fields with a follower beyond 3 m 7 → 6
/// (two-follower) and 12 → 14 (wedge); the formation RMS mean after 5 s lower on 19 of the 21
/// seeds; 0 violations, with noise too. 1 rad/s gave 20 two-follower fields beyond 3 m; 0.6
/// only for turns back toward the reference's heading (0.25 away from it), 10 and 13.
fn turn_within_plan(u: Command, omega_plan: f64, offset: f64) -> Command {
    let cap = omega_plan.abs() + LEADER_TURN_EXCESS;
    let free = crate::tracking::smoothstep(offset / TURN_HELD_WITHIN - 1.0);
    Command::new(u.x, u.y.clamp(-cap, cap) * (1.0 - free) + u.y * free)
}

/// The distance (m) from its reference within which the leader's turn rate is held
/// ([`turn_within_plan`]).
const TURN_HELD_WITHIN: f64 = 1.0;

/// What a follower computed at a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowerOutput {
    /// u_fi,k.
    pub u: Command,
    /// Its own estimate ŝ_fi,k|k.
    pub estimate: Pose,
    /// Its estimate of the leader ŝ_l,k|k.
    pub leader_estimate: Pose,
    /// The slot point p_d,k it tracks.
    pub desired: Vector2<f64>,
    /// Its slot at k.
    pub slot: crate::reference::Slot,
    /// Whether the Riccati solve failed and the last good gain was used.
    pub gain_fallback: bool,
    /// What the safety layer did to the command.
    pub safety: Intervention,
}

/// `filter` mode's additions to a follower: the tracking law from any error
/// ([`crate::tracking`]) and slots moved out of clearance discs ([`crate::safe_slot`]).
#[derive(Debug, Clone)]
struct Recovery {
    gains: KanayamaGains,
    blend: Blend,
    guard: SlotGuard,
    discs: Vec<Disc>,
    obstacle_radius: f64,
    /// `[limits] v_max`: the most the tracked point moves at ([`crate::safe_slot::chase_speed`]).
    v_max: f64,
    way: WayRound,
    /// The obstacles' discs (radius `route_radius`) and the other robots' (radius
    /// `robot_radius`) for the route.
    route_discs: Vec<Disc>,
    robot_radius: f64,
    /// d_s + margin: the clearance the safety layer keeps, and its margin, not the tracked
    /// slots' d_r + d_s + margin. With the slots' clearance the way was closed through any gap
    /// under 1.8 m between obstacle centres, though the safety layer lets a robot through from
    /// 1.2 m: a follower already in such a gap turned back and went round the far side of an
    /// obstacle at v_max, 4.9 m from its slot (sweep seed 62595, field 59). On seeds 62595,
    /// 2718 and 424 (200 fields each) fields with a follower beyond 3 m went from 3, 3, 7 to 0,
    /// 0, 2 (1, 0, 2 with 0.8 m).
    route_radius: f64,
    /// The reference heading of the last tick the tracked point moved ([`Self::steady`]).
    heading: Option<f64>,
    /// The shift of the point aimed at while giving way ([`Self::give_way`]) and the way of the
    /// follower the formation waits for, and the distance to another robot within which this
    /// one gives way.
    make_way: MakeWay,
    yield_radius: f64,
    /// Whether it stood aside at the last tick ([`Self::stand_aside`]).
    standing: bool,
    /// For whom it stands or stood aside last, while that one is held ([`Self::stand_aside`]).
    stood: Option<Standing>,
    /// The followers it stood aside for until they stopped getting nearer their points: not
    /// stood aside for again until back within [`GIVE_WAY_FROM`] of them or lost.
    refused: Vec<usize>,
    /// ψ, the heading of the formation frame the slot is laid out in at the last tick
    /// ([`Recovery::frame`]).
    frame: Option<(f64, f64)>,
}

/// `filter` mode: how fast (m/s) a slot may swing sideways beyond the plan's turn as the
/// leader's heading turns ([`Recovery::frame`]). The slots are laid out in the leader's frame,
/// so a leader that turns 1.2 rad in half a second on a detour swings a slot 6 m behind it by
/// 7 m in that time, far beyond what its follower can drive: in the eight-follower wedge the
/// outer followers went 3-9 m off such slots with no obstacle near them. With the frame's turn
/// bounded, fields with a follower beyond 3 m on 200-field wedge sweeps (`formation sweep
/// --scenario branch-b1 --wedge 8`) went from 8, 5, 5, 6, 8 to 0, 1, 3, 4, 3 (seeds 4242, 7,
/// 555, 91, 11; not back at the end 6 to 3), and on thirteen two-follower sweeps from 13 to 7
/// (not back 2 to 0); the RMS after 5 s fell on every one of them. 0.5 and 2 m/s did no better.
const FRAME_SWING: f64 = 1.0;

/// How fast (1/s) the formation frame closes its lag behind the leader's heading
/// ([`Recovery::frame`]). Closed at the bound's rate instead (a pure rate limit), the slot's
/// speed dropped by [`FRAME_SWING`] in one tick when the lag closed, and the follower braked
/// and turned at its 10 rad/s limit: 4 fields of a wedge sweep not back at the end against 2.
/// 1 and 5 /s did no better than 2.
const FRAME_GAIN: f64 = 2.0;

/// Below this speed (m/s) the tracked point counts as standing still: its heading, the
/// direction of a step of under 0.1 mm, is kept from before ([`Recovery::steady`]).
const STILL: f64 = 0.01;

/// From this distance to the tracked point (m) on, a follower whose straight line to it is
/// blocked by an obstacle's disc goes the shortest way round ([`crate::route`]).
const ROUTE_FROM: f64 = 0.5;

/// The leader's [`ROUTE_FROM`]: it goes round only when boxed in, far from its reference. From
/// 0.5 m, as the followers, it took fields not re-formed from 9 to 0 on nine 200-field sweeps
/// but fields with a follower beyond 3 m from 25 to 34 (the leader going round every time the
/// safety layer pushed it half a metre off); from 1.5 m the eight-follower wedge's worst field
/// rose from 0.87 to 1.12 m. From 3 m: 0 not re-formed, 27 beyond 3 m, the wedge's worst 0.99 m.
const LEADER_ROUTE_FROM: f64 = 3.0;

/// How long (s) the leader may stay within [`crate::safety::HELD_RADIUS`] more than
/// [`ROUTE_FROM`] from its reference, the straight line to it blocked, before it goes round from
/// [`ROUTE_FROM`] on as a follower does ([`Stuck`]).
///
/// Short of [`LEADER_ROUTE_FROM`] nothing took a leader held against an obstacle round it: its
/// reference, paced to σ_min by the followers that kept to their slots about the standing leader,
/// crept past the obstacle, and the leader stood at d_s from the obstacle, 0.5-3 m from its
/// reference, for 17 s, v = 0 and its turn rate chattering (wedge + noise sweep seed 59595, field
/// 26; its followers were not back at the end).
const LEADER_STUCK_AFTER: f64 = 2.0;

/// `filter` mode: whether the leader is boxed in short of [`LEADER_ROUTE_FROM`]
/// ([`LEADER_STUCK_AFTER`]).
#[derive(Debug, Clone, Copy, Default)]
struct Stuck {
    /// Where the leader was when last seen to move (or within [`ROUTE_FROM`] of its reference).
    anchor: Option<Vector2<f64>>,
    /// Ticks it has stayed within [`crate::safety::HELD_RADIUS`] of `anchor` since.
    ticks: u32,
    boxed: bool,
}

impl Stuck {
    /// The leader at `p`, its reference at `goal`, the straight line between them `clear` of the
    /// obstacles' discs or not, ticks of `t` (s): whether it is boxed in. It is once it has
    /// stayed within [`crate::safety::HELD_RADIUS`] for [`LEADER_STUCK_AFTER`] while more than
    /// [`ROUTE_FROM`] from its reference, and stays so until it is within [`ROUTE_FROM`] of it or
    /// the line is clear.
    fn update(&mut self, p: Vector2<f64>, goal: Vector2<f64>, clear: bool, t: f64) -> bool {
        let away = (p - goal).norm() > ROUTE_FROM;
        match self.anchor {
            Some(a) if away && (p - a).norm() <= crate::safety::HELD_RADIUS => self.ticks += 1,
            _ => {
                self.anchor = Some(p);
                self.ticks = 0;
            }
        }
        self.boxed = away && !clear && (self.boxed || self.ticks as f64 * t >= LEADER_STUCK_AFTER);
        self.boxed
    }
}

/// How much farther (m) than the clearance between two robots (d_s + margin + the noise margin)
/// the leader keeps from the way of the follower the formation waits for ([`MakeWay`]).
const MAKE_WAY_SLACK: f64 = 0.1;

/// The farthest (m) the leader's reference is moved out of a follower's way ([`MakeWay`]).
const MAKE_WAY_MAX: f64 = 1.0;

/// `filter` mode: the leader's reference moved out of the way of the follower the formation
/// waits for.
///
/// The formation stops for a follower held back by obstacles ([`crate::pacing`]), and the
/// leader stands at its reference meanwhile. Where that is beside an obstacle, the leader can
/// close the follower's one way round it: the follower's way round the robots too is far longer
/// than round the obstacles alone ([`ROBOT_DETOUR`]), so it waits behind the leader, which waits
/// for it, for good (sweep seeds 424242 and 80808 with noise, fields 79 and 9: f2 2.5-2.9 m from
/// its tracked point for the last 15 s, the leader 0.6 and 0.9 m from the obstacle f2 had to
/// pass, the field's RMS 1.44 and 1.43 m). While the formation waits (σ below
/// [`GIVE_WAY_BELOW`]) for a follower more than [`GIVE_WAY_FROM`] from the point it tracks, the
/// leader finds that follower's shortest way round the obstacles it sees ([`crate::route`], on
/// discs of d_s + margin) and, if it stands closer to it than two robots' clearance plus
/// [`MAKE_WAY_SLACK`], moves its reference away from the way's nearest point by what is
/// missing, at most [`MAKE_WAY_MAX`] in all, at [`GIVE_WAY_RATE`]; the move is kept while the
/// way is clear of it, and taken back at the same rate once the formation moves on (or no way
/// is found). The slots move with the leader, so the follower's tracked point moves by as much.
/// The leader's CSV `x_d, y_d` stay its reference without the move, so the move counts as the
/// leader's deviation.
#[derive(Debug, Clone)]
struct MakeWay {
    router: crate::route::Router,
    discs: Vec<Disc>,
    /// d_s + margin: the discs round the obstacles of the follower's way.
    radius: f64,
    /// The clearance between two robots plus [`MAKE_WAY_SLACK`].
    clearance: f64,
    /// The reference's move now.
    shift: Vector2<f64>,
    /// The way nearest the robot ([`Self::target_nearest`]).
    nearest: Vec<Vector2<f64>>,
}

impl MakeWay {
    fn new(scenario: &Scenario) -> Self {
        let io = &scenario.ioaa;
        Self {
            router: crate::route::Router::default(),
            discs: Vec::new(),
            radius: io.d_s + io.margin,
            clearance: io.d_s + io.margin + scenario.noise_margin() + MAKE_WAY_SLACK,
            shift: Vector2::zeros(),
            nearest: Vec::new(),
        }
    }

    /// The reference's move this tick, for the leader at `me` and the follower the formation
    /// waits for going from `held.0` to `held.1` (`None`: no follower waited for) round the
    /// `obstacles` (centres) the leader sees.
    fn update(
        &mut self,
        me: Vector2<f64>,
        held: Option<(Vector2<f64>, Vector2<f64>)>,
        obstacles: impl Iterator<Item = Vector2<f64>>,
        t: f64,
    ) -> Vector2<f64> {
        let target = self.target_nearest(me, held.into_iter(), obstacles).unwrap_or_else(Vector2::zeros);
        self.move_to(target, t)
    }

    /// The move wanted for a robot at `me` out of the way (round the `obstacles`, centres)
    /// of one of the robots going from `.0` to `.1` in `ways`: the way that passes nearest
    /// `me`, the one it stands in if any ([`out_of_the_way`] of the move so far). `None` when
    /// the obstacles close every way off.
    fn target_nearest(
        &mut self,
        me: Vector2<f64>,
        ways: impl Iterator<Item = (Vector2<f64>, Vector2<f64>)>,
        obstacles: impl Iterator<Item = Vector2<f64>>,
    ) -> Option<Vector2<f64>> {
        self.nearest_way(me, ways.map(|(from, to)| ((), from, to)), obstacles)?;
        Some(out_of_the_way(me, &self.nearest, self.clearance, self.shift))
    }

    /// Finds, of the ways of the robots going from `.1` to `.2` in `ways` round the
    /// `obstacles` (centres), the one that passes nearest `me`, keeps it in `self.nearest` and
    /// gives its distance from `me` (infinite if its nearest point cannot be found), its
    /// robot's `.0` and its length. `None` when there is no way.
    fn nearest_way<K>(
        &mut self,
        me: Vector2<f64>,
        ways: impl Iterator<Item = (K, Vector2<f64>, Vector2<f64>)>,
        obstacles: impl Iterator<Item = Vector2<f64>>,
    ) -> Option<(f64, K, f64)> {
        let radius = self.radius;
        self.discs.clear();
        self.discs.extend(obstacles.map(|centre| Disc { centre, radius }));
        let mut best: Option<(f64, K, f64)> = None;
        for (key, from, to) in ways {
            let Some(length) = self.router.shortest(from, to, &self.discs) else { continue };
            let d = crate::route::nearest_on(self.router.path(), me).map_or(f64::INFINITY, |c| (me - c).norm());
            if best.as_ref().is_none_or(|b| d < b.0) {
                best = Some((d, key, length));
                self.nearest.clear();
                self.nearest.extend_from_slice(self.router.path());
            }
        }
        best
    }

    /// The move, taken toward `target` at [`GIVE_WAY_RATE`].
    fn move_to(&mut self, target: Vector2<f64>, t: f64) -> Vector2<f64> {
        approach(&mut self.shift, target, GIVE_WAY_RATE * t);
        self.shift
    }
}

/// The move of a robot at `me`, already moved by `shift`, that takes it `clearance` from the
/// polyline `way`: `shift` kept while it is that far already, else added to by what is missing,
/// away from the way's nearest point, and at most [`MAKE_WAY_MAX`] long in all.
fn out_of_the_way(me: Vector2<f64>, way: &[Vector2<f64>], clearance: f64, shift: Vector2<f64>) -> Vector2<f64> {
    let Some(c) = crate::route::nearest_on(way, me) else { return shift };
    let d = (me - c).norm();
    if d >= clearance || d <= 1e-9 {
        return shift;
    }
    let target = shift + (me - c) / d * (clearance - d);
    let n = target.norm();
    if n > MAKE_WAY_MAX { target * (MAKE_WAY_MAX / n) } else { target }
}

/// Moves `shift` toward `target` by at most `step` (m).
fn approach(shift: &mut Vector2<f64>, target: Vector2<f64>, step: f64) {
    let change = target - *shift;
    let n = change.norm();
    *shift += if n > step { change * (step / n) } else { change };
}

/// How far ahead along that way the follower aims (m).
const ROUTE_LOOKAHEAD: f64 = 0.6;

/// A follower's way round the other robots is taken only if it is at most this much longer
/// (m) than its way round the obstacles alone. Else it goes the obstacles' way and the safety
/// layer holds it behind the robots in it until they move on: the way round a pack of
/// followers led one 2.5 m back and round them (wedge sweep seed 8642 field 3, 4.8 m from its
/// slot), while the gap it waited at opened within a second. Chosen on sweep seeds 8642, 2468
/// and 4040 (200 fields, two-follower and wedge, with and without noise: fields with a
/// follower beyond 3 m 44 with no such limit, 31 at 3 m, 22 at 1.5, 15 at 0.75, 18 at 0.3; at
/// 0 it is 32 and three fields are not back at the end: the leader's disc, which a follower
/// whose slot is beyond it must go round, counts as well); on seeds 31415, 97531 and 12121,
/// not used to choose it, 29 without and 17 at 0.75.
const ROBOT_DETOUR: f64 = 0.75;

/// How far (m) a follower in formation steps aside for a robot next to it while the formation
/// waits ([`Recovery::give_way`]). Chosen with [`GIVE_WAY_RANGE`] on thirteen sweep seeds (200
/// fields, two-follower and wedge, with and without noise): fields with a follower beyond 3 m
/// 9 without giving way, 9 at 0.5 m, 11 at 0.8 m, 7 at 0.5 m with the range 0.3 m; on six
/// seeds not used to choose it 7 without and 3 with, on three run only after it was chosen
/// 2 and 1.
const GIVE_WAY: f64 = 0.5;

/// Another robot closer than d_s + the noise margin + this (m) has a follower in formation
/// give way to it ([`Recovery::give_way`]); 0.15 m gave 9 fields beyond 3 m where 0.3 gave 7.
const GIVE_WAY_RANGE: f64 = 0.3;

/// The pace below which the formation counts as waiting ([`Recovery::give_way`]): σ* is 0.6
/// at a largest follower error of about 1.7 m ([`crate::pacing::target_rate`]). From 0.9 on
/// nineteen seeds: 9 fields beyond 3 m against 10, but a field's RMS 1.32 m and 10 not back.
const GIVE_WAY_BELOW: f64 = 0.6;

/// A follower farther than this (m) from the point it aims at does not give way: it is the
/// one held back, or on its way back. 0.6 and 1.5 m gave 8 fields beyond 3 m on the thirteen
/// seeds against 7.
const GIVE_WAY_FROM: f64 = 1.0;

/// How fast (m/s) the shift of the aimed point moves when giving way begins or ends.
const GIVE_WAY_RATE: f64 = 1.0;

/// A follower not in formation stands aside for one held farther back by more than this (m)
/// ([`Recovery::stand_aside`]); the margin keeps two such followers from taking turns.
const STAND_ASIDE_MARGIN: f64 = 0.5;

/// How much farther (m) than two robots' clearance the way of the follower held farther back
/// may pass for a follower to stand aside for it ([`Recovery::stand_aside`]): once out to the
/// clearance it stays there, not back into the way.
const STAND_ASIDE_RANGE: f64 = 0.3;

/// A follower standing aside stops standing for one whose way round the obstacles has not got
/// shorter by [`STAND_ASIDE_PROGRESS`] for this long (s) ([`Recovery::stand_aside`]).
const STAND_ASIDE_PATIENCE: f64 = 2.0;

/// How much (m) the way of the follower stood aside for must get shorter than it has been, for
/// the one standing aside to keep standing ([`STAND_ASIDE_PATIENCE`]).
const STAND_ASIDE_PROGRESS: f64 = 0.2;

/// A follower standing aside stops standing for one whose way round the obstacles has got
/// longer by this (m) than it has been: its point is going away, not it coming
/// ([`Recovery::stand_aside`]).
const STAND_ASIDE_SLACK: f64 = 0.5;

/// For whom a follower stands aside ([`Recovery::stand_aside`]).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Standing {
    /// The follower stood aside for (its index among the followers).
    who: usize,
    /// The shortest its way round the obstacles has been (m) while this one stood.
    shortest: f64,
    /// How long (s) that has not got shorter by [`STAND_ASIDE_PROGRESS`].
    idle: f64,
}

/// What a follower in `filter` mode aims at ([`Recovery::give_way`]).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Aim {
    /// Its tracked point, shifted while it makes way, moving as the reference does.
    Track(Vector2<f64>),
    /// A point where it stands still, aside from the way of a follower held farther back.
    Stand(Vector2<f64>),
}

#[cfg(test)]
impl Aim {
    /// The point aimed at, either way.
    fn point(self) -> Vector2<f64> {
        match self {
            Self::Track(p) | Self::Stand(p) => p,
        }
    }
}

/// The tracking-law gains matching the LQR gain at the leader's initial speed on a straight
/// line ([`KanayamaGains::matching`]).
fn matching_gains(scenario: &Scenario) -> KanayamaGains {
    let (h, n) = scenario.lqr_weights();
    let v0 = scenario.leader.profile.v.at(0.0);
    let r = Pose::zeros();
    let u = Command::new(v0, 0.0);
    let t = scenario.period;
    let k = LqrSolver::new(h, n)
        .solve(&crate::model::jacobian_state(&r, &u, t), &crate::model::jacobian_input(&r, t))
        .map_or_else(|_| Matrix2x3::zeros(), |l| l.k);
    KanayamaGains::matching(&k, v0).faster(RECOVERY_BANDWIDTH)
}

/// `filter` mode: how much faster than the LQR the large-error tracking law converges
/// ([`KanayamaGains::faster`]). Matched to the LQR (1) a follower pushed 0.6 m off its slot by
/// the safety layer took 4-5 s to come back, and that lag was most of the formation RMS of a
/// typical obstacle field (median field 0.17 m against 0.015 m in `paper` mode, sweep seed
/// 424242). 3 took the RMS mean of 200 fields from 0.27 to 0.14 m (seed 7) and from 0.24 to
/// 0.12 m (424242); on seeds never used to choose it, 20261216 and 5150, from 0.22 to 0.11 and
/// 0.23 to 0.12 m. 4 and 6 gave no more (0.14-0.15 m on seed 7). Near the reference the LQR is
/// used alone, so this changes nothing there.
const RECOVERY_BANDWIDTH: f64 = 3.0;

/// A follower's view of the other robots, the leader first, each follower in order: where
/// they are measured, the points they tracked with the commands applied up to this tick, and
/// whether the plant brakes them.
#[derive(Debug, Clone, Copy)]
struct Others<'a> {
    at: &'a [Vector2<f64>],
    tracked: &'a [Vector2<f64>],
    lost: &'a [bool],
}

#[cfg(test)]
impl<'a> Others<'a> {
    /// Robots measured `at` these positions, with no tracked points known.
    fn measured(at: &'a [Vector2<f64>]) -> Self {
        Self { at, tracked: &[], lost: &[] }
    }
}

impl Others<'_> {
    /// The ways (from where they are to the points they track) of the followers more than
    /// `beyond` (m) from their tracked points and not lost.
    fn held_beyond(&self, beyond: f64) -> impl Iterator<Item = (Vector2<f64>, Vector2<f64>)> + '_ {
        self.held_beyond_by_index(beyond).map(|(_, q, d)| (q, d))
    }

    /// [`Self::held_beyond`] with each follower's index among the followers.
    fn held_beyond_by_index(&self, beyond: f64) -> impl Iterator<Item = (usize, Vector2<f64>, Vector2<f64>)> + '_ {
        let lost = followers(self.lost);
        followers(self.tracked)
            .iter()
            .zip(followers(self.at))
            .enumerate()
            .filter(move |(i, (d, q))| !lost.get(*i).copied().unwrap_or(false) && (*q - *d).norm() > beyond)
            .map(|(i, (d, q))| (i, *q, *d))
    }
}

/// The followers' rows of an [`Others`] list: all but its first, the leader's.
fn followers<T>(rows: &[T]) -> &[T] {
    rows.get(1..).unwrap_or(&[])
}

impl Recovery {
    fn new(scenario: &Scenario) -> Self {
        let io = &scenario.ioaa;
        Self {
            gains: matching_gains(scenario),
            blend: Blend::default(),
            guard: SlotGuard::new(),
            discs: Vec::new(),
            obstacle_radius: io.d_r + io.d_s + io.margin,
            v_max: scenario.limits.v_max,
            way: WayRound::new(ROUTE_FROM),
            route_discs: Vec::new(),
            robot_radius: io.d_s + io.margin + scenario.noise_margin(),
            route_radius: io.d_s + io.margin,
            heading: None,
            frame: None,
            make_way: MakeWay::new(scenario),
            yield_radius: io.d_s + scenario.noise_margin() + GIVE_WAY_RANGE,
            standing: false,
            stood: None,
            refused: Vec::new(),
        }
    }

    /// Forgets what it carried from tick to tick (a follower that missed ticks): the tracked
    /// point, the still point's heading, the formation frame and the shift of giving way.
    fn forget(&mut self) {
        self.guard.reset();
        self.heading = None;
        self.frame = None;
        self.make_way.shift = Vector2::zeros();
        self.standing = false;
        self.stood = None;
        self.refused.clear();
    }

    /// The point this follower aims at. A follower [`GIVE_WAY_FROM`] or more from its tracked
    /// point `p` (or standing aside at the last tick) stands aside for a follower held farther
    /// back if there is one in its way ([`Self::stand_aside`], [`Aim::Stand`]; the shift of
    /// making way is kept as it was meanwhile). Else its
    /// tracked point shifted while this follower is within [`GIVE_WAY_FROM`] of the point it
    /// aims at ([`Aim::Track`]); the shift moves toward what is wanted
    /// (or back to zero) at [`GIVE_WAY_RATE`]. Wanted is, if other followers are more than
    /// [`GIVE_WAY_FROM`] from the points they track (`others`' tracked points), the move out of
    /// the way of the one whose way round the obstacles this one sees passes nearest it, as
    /// the leader makes way ([`MakeWay::target_nearest`]); else, while the formation waits
    /// (`pace` below [`GIVE_WAY_BELOW`]), up to [`GIVE_WAY`] away from the nearest other robot
    /// within `yield_radius`.
    ///
    /// The pacing slows the whole formation for a follower held back, and so the followers
    /// that hold it: wedge + noise seed 8642 field 98, f6 stood 0.75 m behind f7, which kept
    /// to its slot in the only way between two overlapping obstacles, for 8 s, while f6's slot
    /// moved 5 m on; two-follower + noise seed 97531 field 21, f1 near its slot closed the gap
    /// between itself and an obstacle that f2 had to take, for 5 s. A follower in formation
    /// next to another robot while the formation waits is probably in its way, and stepping
    /// half a metre aside opens the way. But half a metre straight away from the nearest
    /// robot did not open every way: sweep seed 76717, field 39, f1 kept 0.6 m from f2 in the
    /// way f2 had to take round an obstacle, the formation stopped for f2, and f2 stood 2.6 m
    /// from its point for the last 20 s (the field's RMS 1.50 m). Moved out of the way of the
    /// follower waited for, on twenty sweep seeds never used to tune (80 sweeps of 200 fields,
    /// two-follower and wedge, with and without noise; with the corner vertices of
    /// [`crate::route`]) sweeps missing a target went from 6 to 1, fields not back at the end
    /// from 11 to 7. That was for the follower farthest from its point, and only while the
    /// formation waited (σ below 0.6, a follower about 1.7 m off): a follower 1.1-1.7 m from
    /// its point, which slid round the far side of an obstacle, stood 2 s behind one in
    /// formation 0.72 m from it in the only way left, while the formation still moved at σ =
    /// 0.6-0.9, then went round the other side, 3.07 m from its point (wedge + noise sweep
    /// seed 47004, field 60). Made way for at any pace, the held follower whose way passes
    /// nearest: every follower within 2.2 m of its point there (README, "Making way at any
    /// pace").
    /// The deviation this costs is counted: the CSV's `x_d, y_d` stay the tracked point, not
    /// the shifted one.
    fn give_way(&mut self, p: Vector2<f64>, own: &Pose, pace: f64, others: &Others<'_>, t: f64) -> Aim {
        let from = own.xy();
        let mut target = Vector2::zeros();
        let mine = (from - p).norm();
        let aside = if self.standing || mine >= GIVE_WAY_FROM { self.stand_aside(from, mine, others, t) } else { None };
        self.standing = aside.is_some();
        if let Some(aside) = aside {
            return Aim::Stand(aside);
        }
        if (from - p - self.make_way.shift).norm() < GIVE_WAY_FROM {
            let held = others.held_beyond(GIVE_WAY_FROM);
            let obstacles = self.discs.iter().map(|d| d.centre);
            target = match self.make_way.target_nearest(from, held, obstacles) {
                Some(out) => out,
                None if pace >= GIVE_WAY_BELOW => target,
                None => others
                    .at
                    .iter()
                    .map(|c| (c, (from - c).norm()))
                    .filter(|(_, d)| *d < self.yield_radius)
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .map_or(target, |(c, d)| (from - c) / d.max(1e-9) * GIVE_WAY),
            };
        }
        Aim::Track(p + self.make_way.move_to(target, t))
    }

    /// Where a follower at `from`, `mine` (m) from the point it tracks and more than
    /// [`GIVE_WAY_FROM`], stands aside for another follower held farther back: one more than
    /// [`STAND_ASIDE_MARGIN`] farther from its own tracked point (and not lost) whose way round
    /// the obstacles passes within two robots' clearance plus [`STAND_ASIDE_RANGE`] of it
    /// (the nearest such way, [`MakeWay::nearest_way`]). It stands there, moved out to that
    /// clearance where it is closer ([`out_of_the_way`]). `None`: nobody to stand aside for.
    ///
    /// A follower in formation makes way by moving the point it aims at ([`Self::give_way`]),
    /// and so itself, which is at that point. One not at its point hardly moves that way.
    /// Two-follower sweep seed 298914, field 148: f1 stood 0.6 m from f2, 1.0-1.1 m from its
    /// point, which lay beyond f2; f2's point slid round the far side of a wall of three
    /// obstacles, and f2's way round it passed between f1 and the wall, 0.2 m too close to f1.
    /// f1's shift grew toward it at [`GIVE_WAY_RATE`] and moved the point beyond f2, but f1
    /// itself went from 0.58 to only 0.74 m from that way in 1.5 s; then f2 went round at
    /// 5 m/s, 3.38 m from its point. Standing aside, f1 backs out of the way and f2 goes
    /// round the near side, 2.67 m at most from its point. The one farther off goes first.
    /// Two followers neither of which is in formation can also wait for each other for good:
    /// two-follower + noise seed 944754, field 190 (a seed drawn after this was written), f1
    /// 2.9 m and f2 2.1 m from their points, each one's way round three obstacles through the
    /// other, stood from 20 s to the end with the formation stopped for them (f1 3.43 m off at
    /// 40 s, the field's RMS 1.99 m); with f2 standing aside both are back.
    ///
    /// It stands only while the one it stands for gets nearer its point: once that one's way
    /// round the obstacles has not got [`STAND_ASIDE_PROGRESS`] shorter than it has been for
    /// [`STAND_ASIDE_PATIENCE`] of standing, or has got [`STAND_ASIDE_SLACK`] longer, this
    /// follower tracks its point again and does not stand aside for that one until it is back
    /// within [`GIVE_WAY_FROM`] of its own point.
    /// Standing for good has its own way to stall the formation: two-follower + noise seed
    /// 67006, field 156, f1 stood aside for f2 for the last 14 s while f2 was held by a leader
    /// boxed in itself, and stood in the leader's way (the leader 3.47 m from its reference
    /// at the end, the field's RMS 1.21 m). README, "Standing aside", has the sweeps.
    fn stand_aside(&mut self, from: Vector2<f64>, mine: f64, others: &Others<'_>, t: f64) -> Option<Vector2<f64>> {
        let held_now = |i: usize| others.held_beyond_by_index(GIVE_WAY_FROM).any(|(j, _, _)| j == i);
        self.refused.retain(|&i| held_now(i));
        if self.stood.is_some_and(|s| !held_now(s.who)) {
            self.stood = None;
        }
        let refused = &self.refused;
        let held = others
            .held_beyond_by_index((mine + STAND_ASIDE_MARGIN).max(GIVE_WAY_FROM))
            .filter(|(i, _, _)| !refused.contains(i));
        let obstacles = self.discs.iter().map(|d| d.centre);
        let (d, who, length) = self.make_way.nearest_way(from, held, obstacles)?;
        let clearance = self.make_way.clearance;
        if d >= clearance + STAND_ASIDE_RANGE {
            return None;
        }
        match &mut self.stood {
            Some(s) if s.who == who => {
                if length < s.shortest - STAND_ASIDE_PROGRESS {
                    s.shortest = length;
                    s.idle = 0.0;
                } else {
                    s.idle += t;
                }
                if s.idle > STAND_ASIDE_PATIENCE || length > s.shortest + STAND_ASIDE_SLACK {
                    self.refused.push(who);
                    self.stood = None;
                    return None;
                }
            }
            _ => self.stood = Some(Standing { who, shortest: length, idle: 0.0 }),
        }
        Some(from + out_of_the_way(from, &self.make_way.nearest, clearance, Vector2::zeros()))
    }

    /// The leader poses `l` (k, k+1, k+2) with their headings replaced by the formation
    /// frame's ψ. ψ turns with the leader's heading θ (its turn over the last tick, fed
    /// forward) plus [`FRAME_GAIN`] times its lag θ − ψ, at most |`omega_plan`| plus
    /// [`FRAME_SWING`] / `l_slot` rad/s: the slot point `l_slot` from the leader never swings
    /// sideways much faster than the plan's own turn carries it, and its speed changes without
    /// a jump when the lag closes. Until the bound first binds ψ = θ exactly; after it the
    /// lag closes within a few seconds (to within 10⁻⁹ rad, then exactly). The swing bound
    /// is scaled by [`crate::pacing::moving_share`] of the leader's pace σ (`pace`), to none at
    /// σ = 0: a formation paced to a stop keeps its frame (`omega_plan`, the plan's σ-scaled
    /// turn, is 0 then too). `elapsed`: ticks since the last call (more than one after missed
    /// ticks).
    fn frame(&mut self, l: [Pose; 3], omega_plan: f64, l_slot: f64, pace: f64, t: f64, elapsed: u64) -> [Pose; 3] {
        let cap = omega_plan.abs() + FRAME_SWING * crate::pacing::moving_share(pace) / l_slot.max(1e-3);
        // From ψ with its lag, θ having turned by `dtheta` over `dt` since.
        let turn = |psi: f64, lag: f64, dtheta: f64, dt: f64, theta: f64| {
            let rate = (dtheta / dt + FRAME_GAIN * lag).clamp(-cap, cap);
            let next = psi + rate * dt;
            if crate::angle::wrap(theta - next).abs() < 1e-9 { theta } else { next }
        };
        let wrap = crate::angle::wrap;
        let psi0 = match self.frame {
            Some((psi, theta)) => turn(psi, wrap(theta - psi), wrap(l[0].z - theta), t * elapsed.max(1) as f64, l[0].z),
            None => l[0].z,
        };
        self.frame = Some((psi0, l[0].z));
        let psi1 = turn(psi0, wrap(l[0].z - psi0), wrap(l[1].z - l[0].z), t, l[1].z);
        let psi2 = turn(psi1, wrap(l[1].z - psi1), wrap(l[2].z - l[1].z), t, l[2].z);
        let with = |p: &Pose, psi: f64| Pose::new(p.x, p.y, psi);
        [with(&l[0], psi0), with(&l[1], psi1), with(&l[2], psi2)]
    }

    /// The reference through the tracked points, made steady where they stand (nearly) still:
    /// the direction of a step of a few µm is noise, and [`through_points`] turned it into
    /// headings that flipped by π and ω_r of ±314 rad/s (a slot held in the corner of two
    /// obstacles' discs, a leader stopped by its own safety layer), which the tracking law
    /// followed to full speed the wrong way. A still point keeps the heading it last moved
    /// with and ω_r = 0; ω_r is bounded by `omega_max` (what the robot can follow).
    fn steady(&mut self, mut r: Reference, omega_max: f64) -> Reference {
        if r.input.x < STILL {
            if let Some(h) = self.heading {
                r.pose.z = h;
            }
            r.input.y = 0.0;
        } else {
            self.heading = Some(r.pose.z);
        }
        r.input.y = r.input.y.clamp(-omega_max, omega_max);
        r
    }

    /// The command: the blend of [`crate::tracking`], or, when the straight line to the tracked
    /// point is blocked by an obstacle's disc (from [`ROUTE_FROM`] on), pursuit along the
    /// shortest way round ([`crate::route`], on discs of radius d_s + margin round the obstacles
    /// of the last [`Self::guard`] and round the other robots: a follower whose slot is on the
    /// far side of the leader goes round it instead of stopping face to face with it). A way
    /// round the robots more than [`ROBOT_DETOUR`] longer than the way round the obstacles
    /// alone is not taken: then the obstacles' way (or the blend, if nothing but robots is in
    /// the way), and the safety layer holds the follower behind the robots.
    fn command(&mut self, own: &Pose, reference: &Reference, u_lqr: Command, others: &[Vector2<f64>]) -> Command {
        let goal = reference.pose.xy();
        let from = own.xy();
        let reach = (goal - from).norm() + self.robot_radius;
        self.route_discs.clear();
        let r = self.route_radius;
        self.route_discs.extend(self.discs.iter().map(|d| Disc { centre: d.centre, radius: r }));
        self.route_discs.extend(
            others
                .iter()
                .filter(|c| (*c - from).norm() < reach)
                .map(|c| Disc { centre: *c, radius: self.robot_radius }),
        );
        let obstacles = self.discs.len();
        let way = self.way.command(own, goal, reference.input.x, &self.route_discs, &self.gains);
        let way = match way {
            // Round the other robots too; a way much longer than round the obstacles alone is
            // not taken: the robots move on and the safety layer holds this one meanwhile.
            Some((u, len)) if obstacles < self.route_discs.len() => {
                match self.way.command(own, goal, reference.input.x, &self.route_discs[..obstacles], &self.gains) {
                    Some((v, alone)) if len > alone + ROBOT_DETOUR => Some((v, alone)),
                    None if len > (goal - from).norm() + ROBOT_DETOUR => None,
                    _ => Some((u, len)),
                }
            }
            way => way,
        };
        match way {
            Some((u, _)) => u,
            None => self.blend.mix(own, reference, u_lqr, &self.gains).0,
        }
    }

    /// The tracked points for the slot points `p` (k, k+1, k+2), out of every obstacle seen in
    /// `scan` (from pose `own`), moving at most [`crate::safe_slot::chase_speed`] at the leader's
    /// pace `pace`. Other robots are left to the safety layer: moving the slot out
    /// of their discs too (d_s + margin) was tried and made the formation worse (followers
    /// pushed each other's slots around): 10 of 200 fields not re-formed instead of 5.
    fn guard(
        &mut self,
        p: [Vector2<f64>; 3],
        own: &Pose,
        scan: &[ObstacleReading],
        pace: f64,
        t: f64,
    ) -> [Vector2<f64>; 3] {
        self.discs.clear();
        self.discs.extend(
            scan.iter()
                .map(|r| Disc { centre: crate::sensor::world_position(own, &r.rel), radius: self.obstacle_radius }),
        );

        let speed = crate::safe_slot::chase_speed(&p, t, self.v_max, pace);
        self.guard.guard(p, &self.discs, speed, t)
    }
}

/// `filter` mode: pursuit of a point along the shortest way round discs, from a distance to it
/// on ([`ROUTE_FROM`] for a follower, [`LEADER_ROUTE_FROM`] for the leader), when the straight
/// line to it is blocked ([`crate::route`]). A follower's way to its
/// tracked point ([`Recovery::command`]) and the leader's to its reference: a leader held by
/// the safety layer against a cluster of overlapping obstacles across its path, which the
/// sideways detour does not clear, stood there for the last 10 s of a run, its reference
/// 12 m on and its followers stopped behind it (sweep seed 91, field 106).
#[derive(Debug, Clone)]
struct WayRound {
    router: crate::route::Router,
    /// From this distance to the goal on (m).
    from: f64,
}

impl WayRound {
    fn new(from: f64) -> Self {
        Self { router: crate::route::Router::default(), from }
    }

    /// The command toward `goal` (m) round `discs` for a robot at `own` whose reference moves
    /// at `v_r`, or `None` when the straight line is clear (or the goal is within `from`, or
    /// there is no way).
    fn command(
        &mut self,
        own: &Pose,
        goal: Vector2<f64>,
        v_r: f64,
        discs: &[Disc],
        gains: &KanayamaGains,
    ) -> Option<(Command, f64)> {
        let from = own.xy();
        if (goal - from).norm() <= self.from || crate::route::clear(from, goal, discs) {
            return None;
        }
        let len = self.router.shortest(from, goal, discs)?;
        let w = along(self.router.path(), ROUTE_LOOKAHEAD);
        Some((crate::tracking::pursue_via(own, w, len, v_r, gains), len))
    }
}

/// The leader's input for the second slot step in `filter` mode: its applied command u_l,k
/// moved on by the plan's own change per tick since the last plan this follower saw (u_l,k+1
/// planned now minus the plan sent `age` ticks ago, over `age`), or u_l,k alone when there is
/// no last plan. A leader correcting an error keeps most of its correction from one tick to
/// the next, so this is what it will apply; the plan alone (the paper's u_l,k+1) is not.
/// ([`FollowerController::step`].) Over a missed tick the change is per tick too: two ticks'
/// change taken as one kinks the slot's predicted path (a reference turn rate of about
/// |Δω| l / (v T), 2.3 rad/s for f2 of paper-part3 from a plan change of 0.009 rad/s a tick),
/// and a follower missing a tick in 15 drifted 2-4 cm off its slot (issue 14).
fn next_leader_input(u: &Command, u_next: &Command, last_plan: Option<&Command>, age: u64) -> Command {
    match last_plan {
        Some(p) => u + (u_next - p) / age.max(1) as f64,
        None => *u,
    }
}

/// The point `d` (m) along the polyline `path` from its start, or its first vertex after the
/// start if that is farther (the aim does not cut the corner of a disc), or its end.
fn along(path: &[Vector2<f64>], d: f64) -> Vector2<f64> {
    match path {
        [a, b, ..] if (b - a).norm() >= d => *b,
        _ => crate::route::advance(path, d),
    }
}

/// After a resume (the leader back, a restarted process, a robot the plant braked) the command
/// moves from what the plant last applied by at most `[limits] a_max`·T and `alpha_max`·T a
/// tick, until the controller's own command has been reached for [`SoftStart::RELEASE`] ticks
/// in a row. Once the ramp the gap at its first tick needs and [`SoftStart::GRACE`] ticks more
/// are over, the limits widen by [`SoftStart::WIDEN`] a tick, up to [`SoftStart::WIDEST`] times
/// the limits, and it lets go the first tick the command is reached. Should the demand still
/// run away after [`SoftStart::AT_WIDEST`] ticks at the widest, they widen on without bound: it
/// ends in bounded time without a jump. (Widened without a cap from the first, a follower whose
/// demand ran 0.3 m/s and 2 rad/s ahead of the ramp 1.8 s after its leader's restart was let go
/// at 6 m/s² against a_max = 2 m/s².) Without it a follower braked to a stop while its
/// leader was restarted asked for 3 m/s at once when the leader came back (38-60 m/s² and
/// 100-130 rad/s² in one tick, against a_max = 2 m/s², alpha_max = 10 rad/s²). A slew limit
/// inside the loop adds lag: where the recovery law's demand changes faster than the limit the
/// loop weaves round the slot, and that kept the demand from being met, so without the bound on
/// its length it never let go (re-armed at every tick a loaded machine missed, it kept f1 of
/// paper-part3 1-2 m off its slot for a whole run: issue 14). A tick missed while the plant
/// held the last command arms it for [`SoftStart::BRIEF`] ticks only ([`Self::arm_brief`],
/// [`FollowerController::catch_up`]). The safety layer comes after it and may still brake
/// harder.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SoftStart {
    /// Ticks in a row the limit has not bound, while armed.
    free: u32,
    /// Ticks left before the limits widen, from its first tick on.
    left: Option<u32>,
    /// Ticks beyond the first gap's ramp before they widen.
    grace: u32,
    /// How much the limits have widened.
    widened: f64,
    /// Ticks at [`Self::WIDEST`] so far (a full arm, [`Self::arm`], the one with a grace: its
    /// widening is capped; [`Self::arm_brief`]'s is not).
    at_widest: u32,
    armed: bool,
}

impl SoftStart {
    /// Ticks in a row without the limit binding after which it lets go.
    pub const RELEASE: u32 = 20;

    /// How many ticks beyond the ramp the gap at its first tick needs it keeps the limits.
    pub const GRACE: u32 = 50;

    /// By how much the limits widen a tick after that.
    pub const WIDEN: f64 = 1.2;

    /// How far the limits of a full arm widen: a robot resuming from a stop never changes its
    /// command faster than this times a_max and alpha_max while the demand comes within reach.
    pub const WIDEST: f64 = 1.75;

    /// Ticks at [`Self::WIDEST`] after which the limits widen on without bound (a demand that
    /// runs away faster than that: the loop weaving under the limit, issue 14).
    pub const AT_WIDEST: u32 = 100;

    /// Ticks [`Self::arm_brief`] keeps the limits before they widen.
    pub const BRIEF: u32 = 2;

    /// Armed: the next commands change within the limits.
    pub fn arm(&mut self) {
        *self = Self { free: 0, left: None, grace: Self::GRACE, widened: 1.0, at_widest: 0, armed: true };
    }

    /// Armed briefly, to spread a held tick's jump (the controller two ticks on from the
    /// command the plant held) within the limits: they hold for [`Self::BRIEF`] ticks, then
    /// widen, since that jump is a tick's change or two. Sized from the gap between the law's
    /// demand and the applied command instead, one that had grown for another reason (the
    /// demand jumping) held a follower to a_max for up to 3 s, and re-armed at every tick a
    /// loaded machine missed (one in 7) it never let go: f1 of paper-part3 ran on at 3 m/s
    /// while its law asked for −3 m/s, 2.5 m past its slot. Already armed, it goes on as it was.
    pub fn arm_brief(&mut self) {
        if !self.armed {
            *self = Self { left: Some(Self::BRIEF), widened: 1.0, armed: true, ..Self::default() };
        }
    }

    /// Whether it is armed.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// `u`, moved from `from` (the command the plant applied last) by at most a_max·T and
    /// alpha_max·T (times what they have widened) while armed.
    pub fn limit(&mut self, u: Command, from: Command, limits: &Limits, t: f64) -> Command {
        if !self.armed {
            return u;
        }
        let (dv, dw) = (limits.a_max * t, limits.alpha_max * t);
        let grace = self.grace;
        let left = self.left.get_or_insert_with(|| {
            let ramp = ((u.x - from.x).abs() / dv).max((u.y - from.y).abs() / dw).ceil();
            (ramp.min(f64::from(u32::MAX / 2)) as u32).saturating_add(grace)
        });
        let widening = *left == 0;
        if widening {
            let full = grace > 0;
            if !full || self.at_widest >= Self::AT_WIDEST {
                self.widened *= Self::WIDEN;
            } else if self.widened < Self::WIDEST {
                self.widened = (self.widened * Self::WIDEN).min(Self::WIDEST);
            } else {
                self.at_widest += 1;
            }
        } else {
            *left -= 1;
        }
        let (dv, dw) = (dv * self.widened, dw * self.widened);
        let out = Command::new(u.x.clamp(from.x - dv, from.x + dv), u.y.clamp(from.y - dw, from.y + dw));
        self.free = if out == u { self.free + 1 } else { 0 };
        self.armed = self.free < if widening { 1 } else { Self::RELEASE };
        out
    }
}

/// A follower: observers of itself and of the leader (eqs. (3)-(7)), the feasible reference
/// to its slot (SPEC §1), LQR gain control (eqs. (11)-(16)).
#[derive(Debug, Clone)]
pub struct FollowerController {
    index: usize,
    period: f64,
    filter_omega: f64,
    shape_speed: f64,
    limits: Limits,
    own: Ekf,
    leader: Ekf,
    lqr: LqrSolver,
    last_u: Option<Command>,
    /// What the plant last applied to this follower (the brake ramps down from it).
    applied: Command,
    last_leader_u: Option<Command>,
    /// The leader's plan u_l,k+1 of the last tick this follower ran (`filter` mode's slot
    /// prediction), and how many ticks before this one that was.
    last_leader_plan: Option<Command>,
    plan_age: u64,
    last_out: Option<FollowerOutput>,
    safety: Option<SafetyFilter>,
    recovery: Option<Recovery>,
    soft: SoftStart,
    /// The other robots' tracked points and lost flags ([`Self::set_others_tracked`]).
    others_tracked: Vec<Vector2<f64>>,
    others_lost: Vec<bool>,
}

impl FollowerController {
    /// Follower `index` (0-based: f1 is 0) of `scenario`.
    pub fn new(scenario: &Scenario, index: usize) -> Self {
        let f = &scenario.followers[index];
        let (h, n) = scenario.lqr_weights();
        let noise = scenario.observer_noise();
        Self {
            index,
            period: scenario.period,
            filter_omega: scenario.ioaa.filter_omega,
            shape_speed: scenario.ioaa_config().shape_speed,
            limits: scenario.limits,
            own: Ekf::new(Pose::from(f.estimate.unwrap_or(f.initial)), noise),
            leader: Ekf::new(scenario.leader_estimate(), noise),
            lqr: LqrSolver::new(h, n),
            last_u: None,
            applied: Command::zeros(),
            last_leader_u: None,
            last_leader_plan: None,
            plan_age: 1,
            last_out: None,
            safety: scenario.safety_filter(),
            recovery: (scenario.safety.mode == SafetyMode::Filter).then(|| Recovery::new(scenario)),
            soft: SoftStart::default(),
            others_tracked: Vec::with_capacity(scenario.followers.len()),
            others_lost: Vec::with_capacity(scenario.followers.len()),
        }
    }

    /// The follower's index (f1 is 0).
    pub fn index(&self) -> usize {
        self.index
    }

    /// A respawned follower: its own observer starts from this tick's measurement, its leader
    /// observer from the leader's.
    pub fn resume(&mut self, z: &Pose, leader_z: &Pose) {
        self.resume_own(z);
        self.resume_leader(leader_z);
    }

    /// A follower that missed ticks (stopped, or far too slow): its own observer starts again
    /// from this tick's measurement (predicting one tick over a gap of many would leave it off
    /// by the distance driven meanwhile, and the EKF then takes seconds to pull it back).
    pub fn resume_own(&mut self, z: &Pose) {
        self.own.restart(*z);
        self.last_u = None;
        self.soft.arm();
        if let Some(r) = &mut self.recovery {
            r.forget();
        }
    }

    /// `missed` ticks were missed (this process stopped, or far too slow): both observers start
    /// again from this tick's measurements. If the plant has been braking this robot meanwhile
    /// (`braked`, the measurement's lost flag) it is a [`Self::resume`] (the soft start armed,
    /// the leader's last plan and the tracked point forgotten). If it held the last command
    /// (a tick or two a loaded machine missed) the rest is kept: the leader's plan from before
    /// the gap, spread over it, still predicts its next command (`next_leader_input`), and the
    /// soft start only spreads the held tick's jump within the limits
    /// ([`SoftStart::arm_brief`]). Resuming at every such miss (arming the soft start, dropping
    /// the plan) kept f1 of paper-part3 weaving 1-2 m round its slot for whole realtime runs
    /// (issue 14).
    pub fn catch_up(&mut self, z: &Pose, leader_z: &Pose, missed: u64, braked: bool) {
        if braked {
            self.resume(z, leader_z);
            return;
        }
        self.own.restart(*z);
        self.last_u = None;
        self.leader.restart(*leader_z);
        self.last_leader_u = None;
        self.plan_age = missed + 1;
        self.soft.arm_brief();
    }

    /// The commands the plant actually applied since the last tick to this follower and to the
    /// leader (they differ from the sent ones when the plant held or braked them): the
    /// observers predict with them.
    pub fn set_applied(&mut self, own: Command, leader: Command) {
        self.applied = own;
        if self.last_u.is_some() {
            self.last_u = Some(own);
        }
        if self.last_leader_u.is_some() {
            self.last_leader_u = Some(leader);
        }
    }

    /// The points the other robots tracked with the commands the plant applied up to this tick
    /// and whether the plant brakes them (the measurement's `tracked` and `lost` rows but this
    /// follower's, in the order of the `others` of the next [`Self::step`]: the leader first),
    /// for that step: in `filter` mode a follower in formation moves out of the way of the
    /// follower more than 1 m from its tracked point whose way passes nearest it, and one not
    /// in formation stands aside for a follower held farther back.
    /// With none set it steps aside from the nearest robot instead, while the formation waits.
    pub fn set_others_tracked(&mut self, others: impl IntoIterator<Item = (Vector2<f64>, bool)>) {
        self.others_tracked.clear();
        self.others_lost.clear();
        for (p, lost) in others {
            self.others_tracked.push(p);
            self.others_lost.push(lost);
        }
    }

    /// The leader came back after being lost: its observer starts again from its measurement.
    pub fn resume_leader(&mut self, leader_z: &Pose) {
        self.leader.restart(*leader_z);
        self.last_leader_u = None;
        self.last_leader_plan = None;
        self.soft.arm();
    }

    /// The leader is lost: keep observing itself and come to a safe stop, braking within
    /// `a_max` and `alpha_max` (and through the safety layer, which keeps d_s from the others).
    pub fn brake(
        &mut self,
        z: &Pose,
        a_max: f64,
        alpha_max: f64,
        scan: &[ObstacleReading],
        others: &[Vector2<f64>],
    ) -> FollowerOutput {
        let t = self.period;
        // From the command the plant applied (after a restart of the observer there is no
        // command of this controller's to predict with).
        let last = match self.last_u {
            Some(u) => {
                self.own.predict(&u, t);
                self.own.update(z);
                u
            }
            None => self.applied,
        };
        let toward_zero = |x: f64, step: f64| x.signum() * (x.abs() - step).max(0.0);
        let u = Command::new(toward_zero(last.x, a_max * t), toward_zero(last.y, alpha_max * t));
        let (u, safety) = match &mut self.safety {
            Some(f) => {
                f.steer_round_robots(false);
                f.filter(u, &Surroundings { own: *z, others, scan })
            }
            None => (u, Intervention::None),
        };
        self.last_u = Some(u);
        self.applied = u;
        let prev = self.last_out;
        let out = FollowerOutput {
            u,
            estimate: self.own.s,
            leader_estimate: self.leader.s,
            desired: prev.map_or(self.own.s.xy(), |p| p.desired),
            slot: prev.map_or(crate::reference::Slot { l: 0.0, phi: 0.0 }, |p| p.slot),
            gain_fallback: false,
            safety,
        };
        self.last_out = Some(out);
        out
    }

    /// One tick: its own measurement, the leader's message, its obstacle scan and the other
    /// robots' measured positions in, command out.
    pub fn step(
        &mut self,
        z: &Pose,
        leader: &LeaderView,
        scan: &[ObstacleReading],
        others: &[Vector2<f64>],
    ) -> FollowerOutput {
        let t = self.period;
        if let Some(u) = self.last_u {
            self.own.predict(&u, t);
            self.own.update(z);
        }
        if let Some(u) = self.last_leader_u {
            self.leader.predict(&u, t);
            self.leader.update(&leader.z);
        }
        // The slot as the leader's shape filters will move it, at its pace.
        let s0 = leader.slot;
        let s1 = s0.advanced(self.filter_omega, self.shape_speed, t * leader.pace);
        let s2 = s1.advanced(self.filter_omega, self.shape_speed, t * leader.pace);
        let l0 = self.leader.s;
        let own = self.own.s;
        // The slot points at k, k+1, k+2 (with a constant shape these are SPEC §1's
        // `follower_reference`, operation for operation).
        let l1 = step(&l0, &leader.u, t);
        // The planned u_l,k+1 is the reference's input, u_l,k the applied command. Where they
        // differ (a leader correcting an error, or deflected by the safety layer) the kink
        // between the two slot steps is a reference turn rate of about |Δω| l / (v T): a
        // correction of 0.06 rad/s after an 80 ms stall gave f1 (l = 1.5 m) ω_r = 6.9 rad/s and
        // a 0.3 m excursion that took 4 s to die out; 0.3 rad/s after a leader restart gave
        // 24 rad/s. `filter` mode predicts the leader's next command instead
        // ([`next_leader_input`]).
        let next = match &self.recovery {
            Some(_) => next_leader_input(&leader.u, &leader.u_next, self.last_leader_plan.as_ref(), self.plan_age),
            None => leader.u_next,
        };
        self.last_leader_plan = Some(leader.u_next);
        let elapsed = std::mem::replace(&mut self.plan_age, 1);
        let l2 = step(&l1, &next, t);
        let [l0, l1, l2] = match &mut self.recovery {
            Some(rec) => rec.frame([l0, l1, l2], leader.u_next.y, s0.slot().l, leader.pace, t, elapsed),
            None => [l0, l1, l2],
        };
        let p = [slot_point(&l0, &s0.slot()), slot_point(&l1, &s1.slot()), slot_point(&l2, &s2.slot())];
        let q = match &mut self.recovery {
            Some(rec) => rec.guard(p, &own, scan, leader.pace, t),
            None => p,
        };
        let reference = through_points(q[0], q[1], q[2], t);
        let reference = match &mut self.recovery {
            Some(rec) => rec.steady(reference, self.limits.omega_max),
            None => reference,
        };
        // While the formation waits, a follower in formation steps aside for a robot next to it
        // (Recovery::give_way); `reference` stays what the CSV records.
        let aimed = match &mut self.recovery {
            Some(rec) => {
                let view = Others { at: others, tracked: &self.others_tracked, lost: &self.others_lost };
                match rec.give_way(q[0], &own, leader.pace, &view, t) {
                    Aim::Track(w) => Reference { pose: Pose::new(w.x, w.y, reference.pose.z), input: reference.input },
                    Aim::Stand(w) => Reference { pose: Pose::new(w.x, w.y, own.z), input: Command::zeros() },
                }
            }
            None => reference,
        };
        let (u, gain_fallback) = track(&mut self.lqr, &own, &aimed, t);
        let u = match &mut self.recovery {
            Some(rec) => rec.command(&own, &aimed, u, others),
            None => u,
        };
        let u = self.soft.limit(saturate(u, &self.limits), self.applied, &self.limits, t);
        let (u, safety) = match &mut self.safety {
            Some(f) => {
                // Away from its slot it steers round the other robots (SafetyFilter docs).
                f.steer_round_robots(self.recovery.is_some() && (own.xy() - reference.pose.xy()).norm() > ROUTE_FROM);
                f.filter(u, &Surroundings { own: *z, others, scan })
            }
            None => (u, Intervention::None),
        };
        self.last_u = Some(u);
        self.applied = u; // until the plant says otherwise (set_applied)
        self.last_leader_u = Some(leader.u);
        let out = FollowerOutput {
            u,
            estimate: self.own.s,
            leader_estimate: self.leader.s,
            desired: reference.pose.xy(),
            slot: s0.slot(),
            gain_fallback,
            safety,
        };
        self.last_out = Some(out);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::slot_point;

    #[test]
    fn the_leader_turns_at_most_a_little_faster_than_its_plan_near_its_reference() {
        let u = Command::new(0.2, -8.0);
        // Near the reference: the plan's 0.6 rad/s plus the excess, on either side.
        let held = turn_within_plan(u, 0.6, 0.1);
        assert_eq!(held, Command::new(0.2, -(0.6 + LEADER_TURN_EXCESS)));
        assert_eq!(turn_within_plan(-u, -0.6, 0.0).y, 0.6 + LEADER_TURN_EXCESS);
        // Within the cap: unchanged.
        assert_eq!(turn_within_plan(Command::new(1.0, 0.7), 0.6, 0.2), Command::new(1.0, 0.7));
        // Far from it (twice the distance on) the tracking law's turn as it is, and in between a
        // turn rate that grows with the distance.
        assert_eq!(turn_within_plan(u, 0.6, 2.0 * TURN_HELD_WITHIN), u);
        let mid = turn_within_plan(u, 0.6, 1.5 * TURN_HELD_WITHIN).y;
        assert!(mid < held.y && mid > u.y, "{mid}");
    }

    /// The leader of paper-part1 in `mode`, stepped `ticks` ticks on its own reference with the
    /// followers at `followers(k, leader pose)`; returns it and the path of its reference.
    fn drive(
        mode: &str,
        ticks: u64,
        followers: impl Fn(u64, &Pose, &[SlotState]) -> Vec<Vector2<f64>>,
    ) -> (LeaderController, Vec<Vector2<f64>>) {
        drive_among(mode, ticks, &[], followers)
    }

    /// [`drive`] among `obstacles`, which the leader's sensor sees within d_l.
    fn drive_among(
        mode: &str,
        ticks: u64,
        obstacles: &[Vector2<f64>],
        followers: impl Fn(u64, &Pose, &[SlotState]) -> Vec<Vector2<f64>>,
    ) -> (LeaderController, Vec<Vector2<f64>>) {
        let s = Scenario::load("paper-part1", &[format!("safety.mode={mode}")]).unwrap_or_else(|e| panic!("{e}"));
        let mut ctrl = LeaderController::new(&s);
        let mut pose = s.leader_initial();
        let mut refs = Vec::new();
        let mut scan = Vec::new();
        for k in 0..ticks {
            crate::sensor::scan(&pose, obstacles, s.ioaa.d_l, &mut scan);
            let others = followers(k, &pose, ctrl.ioaa().slots());
            let out = ctrl.step(k, &pose, &scan, &others);
            refs.push(out.reference);
            pose = step(&pose, &out.msg.u, s.period);
        }
        (ctrl, refs)
    }

    /// The distance from `p` to the polyline `path`.
    fn to_path(p: &Vector2<f64>, path: &[Vector2<f64>]) -> f64 {
        path.windows(2)
            .map(|w| {
                let (a, b) = (w[0], w[1]);
                let ab = b - a;
                let s = ((p - a).dot(&ab) / ab.norm_squared().max(1e-18)).clamp(0.0, 1.0);
                (p - (a + s * ab)).norm()
            })
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn a_detour_keeps_its_path_when_the_reference_waits_for_a_follower() {
        let on_slots = |leader: &Pose, slots: &[SlotState]| -> Vec<Vector2<f64>> {
            slots.iter().map(|s| slot_point(leader, &s.slot())).collect()
        };
        // An obstacle 0.2 m left of the reference's path 8 s in: part one, the leader detours.
        let (_, free) = drive("filter", 3000, |_, l, s| on_slots(l, s));
        let (a, b) = (free[800], free[801]);
        let left = Vector2::new(a.y - b.y, b.x - a.x).normalize();
        let obstacle = [a + 0.2 * left];
        // With the followers on their slots, and with f2 standing still from 2 s on: the
        // reference slows to σ_min before the obstacle comes into range.
        let (_, formed) = drive_among("filter", 3000, &obstacle, |_, l, s| on_slots(l, s));
        let held_at = Vector2::new(1.0, 1.0);
        // (60 s: at σ_min the reference covers the first 10 s of its path in about 55.)
        let (held, waited) = drive_among("filter", 6000, &obstacle, |k, l, s| {
            let mut p = on_slots(l, s);
            if k >= 200 {
                p[1] = held_at;
            }
            p
        });
        assert!((held.pace() - PacingParams::default().min_rate).abs() < 1e-12, "{}", held.pace());
        let wide = formed.iter().map(|p| to_path(p, &free)).fold(0.0, f64::max);
        assert!(wide > 0.5, "the detour is {wide} m wide");
        // The slowed reference goes as far as the detour's end and keeps to its path.
        let len = |r: &[Vector2<f64>]| r.windows(2).map(|w| (w[1] - w[0]).norm()).sum::<f64>();
        assert!(len(&waited) > len(&free[..1000]), "{} m", len(&waited));
        // (1.2 cm: it meets the obstacle a tick of its progress apart; with the detour's ramp
        // in time, 0.71 m.)
        let off = waited.iter().map(|p| to_path(p, &formed)).fold(0.0, f64::max);
        assert!(off < 0.05, "{off} m off the detour's path");
    }

    #[test]
    fn the_reference_waits_for_a_follower_left_behind_and_not_in_paper_mode() {
        // Both followers on their slots until 5 s, then f2 stands still where it is.
        let on_slots = |k: u64, leader: &Pose, slots: &[SlotState], hold: bool| -> Vec<Vector2<f64>> {
            let _ = k;
            slots
                .iter()
                .map(|s| slot_point(leader, &s.slot()))
                .enumerate()
                .map(|(i, p)| if hold && i == 1 { Vector2::new(2.3, 5.0) } else { p })
                .collect()
        };
        let (formed, a) = drive("filter", 1000, |k, l, s| on_slots(k, l, s, false));
        assert_eq!(formed.pace(), 1.0);
        let (paper, b) = drive("paper", 1000, |k, l, s| on_slots(k, l, s, false));
        assert_eq!(paper.pace(), 1.0);
        // Formed: σ stays 1 and the reference is the paper's, bit for bit.
        assert_eq!(a, b);
        let (held, c) = drive("filter", 1000, |k, l, s| on_slots(k, l, s, k >= 500));
        assert!((held.pace() - PacingParams::default().min_rate).abs() < 1e-12, "{}", held.pace());
        assert_eq!(a[..500], c[..500]);
        // From then on the reference covers a third of the way or less.
        let len = |r: &[Vector2<f64>]| r.windows(2).map(|w| (w[1] - w[0]).norm()).sum::<f64>();
        assert!(len(&c[500..]) < 0.5 * len(&a[500..]), "{} against {}", len(&c[500..]), len(&a[500..]));
        // A lost follower does not hold it back.
        let s = Scenario::load("paper-part1", &[]).unwrap_or_else(|e| panic!("{e}"));
        let mut ctrl = LeaderController::new(&s);
        ctrl.set_lost(1, true);
        let mut pose = s.leader_initial();
        for k in 0..1000 {
            let others = on_slots(k, &pose, ctrl.ioaa().slots(), k >= 500);
            let u = ctrl.step(k, &pose, &[], &others).msg.u;
            pose = step(&pose, &u, s.period);
        }
        assert_eq!(ctrl.pace(), 1.0);
    }

    #[test]
    fn the_reference_stops_for_a_follower_far_from_the_point_it_tracks() {
        // Both followers on their slots as IOAA lays them out, so the slots' error is 0; from
        // 5 s on f2 reports tracking a point 3 m from where it is (a slot moved out of an
        // obstacle's disc, the follower held behind the obstacle).
        let s = Scenario::load("paper-part1", &[]).unwrap_or_else(|e| panic!("{e}"));
        let run = |lost: bool| {
            let mut ctrl = LeaderController::new(&s);
            ctrl.set_lost(1, lost);
            let mut pose = s.leader_initial();
            let mut refs = Vec::new();
            for k in 0..1000 {
                let others: Vec<Vector2<f64>> =
                    ctrl.ioaa().slots().iter().map(|sl| slot_point(&pose, &sl.slot())).collect();
                let mut tracked = others.clone();
                if k >= 500 {
                    tracked[1] += Vector2::new(0.0, 3.0);
                }
                ctrl.set_tracked(tracked);
                let out = ctrl.step(k, &pose, &[], &others);
                refs.push(out.reference);
                pose = step(&pose, &out.msg.u, s.period);
            }
            (ctrl.pace(), refs)
        };
        let (pace, refs) = run(false);
        assert_eq!(pace, 0.0);
        // Within the acceleration bound it stands still: the last second's reference moves
        // by less than a millimetre.
        let moved = (refs[999] - refs[899]).norm();
        assert!(moved < 1e-3, "{moved} m");
        // A lost follower does not stop it.
        assert_eq!(run(true).0, 1.0);
    }

    #[test]
    fn a_leader_held_still_away_from_its_reference_counts_as_boxed_in() {
        let t = 0.01;
        let after = (LEADER_STUCK_AFTER / t).round() as usize;
        let goal = Vector2::new(2.0, 0.0);
        let mut s = Stuck::default();
        // Held (jittering by 5 cm) 2 m from its reference, the line blocked: boxed in after
        // LEADER_STUCK_AFTER, not before.
        for i in 0..after {
            let p = Vector2::new(0.05 * (i % 2) as f64, 0.0);
            assert!(!s.update(p, goal, false, t), "tick {i}");
        }
        assert!(s.update(Vector2::zeros(), goal, false, t));
        // Boxed in, it stays so while it moves round, until the line is clear.
        assert!(s.update(Vector2::new(0.5, 1.0), goal, false, t));
        assert!(!s.update(Vector2::new(1.0, 1.0), goal, true, t));
        // Near its reference it never is.
        let mut near = Stuck::default();
        assert!((0..2 * after).all(|_| !near.update(Vector2::new(1.6, 0.0), goal, false, t)));
        // Moving (0.2 m a second, beyond HELD_RADIUS within the time) it is not either.
        let mut moving = Stuck::default();
        assert!((0..2 * after).all(|i| !moving.update(Vector2::new(0.0, 0.002 * i as f64), goal, false, t)));
    }

    #[test]
    fn the_leader_moves_out_of_a_way_by_what_is_missing() {
        let way = [Vector2::new(0.0, 0.0), Vector2::new(4.0, 0.0)];
        // 0.3 m from the way, 0.8 m wanted: 0.5 m more, straight away from it.
        let s = out_of_the_way(Vector2::new(1.0, 0.3), &way, 0.8, Vector2::zeros());
        assert!((s - Vector2::new(0.0, 0.5)).norm() < 1e-12, "{s:?}");
        // Far enough already: the move so far is kept.
        let kept = Vector2::new(0.0, 0.4);
        assert_eq!(out_of_the_way(Vector2::new(1.0, 0.9), &way, 0.8, kept), kept);
        // Never more than MAKE_WAY_MAX in all.
        let s = out_of_the_way(Vector2::new(1.0, -0.1), &way, 0.8, Vector2::new(0.0, -0.6));
        assert!((s.norm() - MAKE_WAY_MAX).abs() < 1e-12 && s.y < 0.0, "{s:?}");
        // The leader's reference moves there at GIVE_WAY_RATE, and back once nobody is waited for.
        let s = Scenario::load("paper-part1", &["noise.enabled=true".to_string()]).unwrap_or_else(|e| panic!("{e}"));
        let mut mw = MakeWay::new(&s);
        let clearance = s.ioaa.d_s + s.ioaa.margin + s.noise_margin() + MAKE_WAY_SLACK;
        let me = Vector2::new(1.0, 0.3);
        let held = Some((Vector2::new(-2.0, 0.0), Vector2::new(4.0, 0.0)));
        let t = s.period;
        let first = mw.update(me, held, std::iter::empty(), t);
        assert!((first - Vector2::new(0.0, GIVE_WAY_RATE * t)).norm() < 1e-12, "{first:?}");
        let mut shift = first;
        for _ in 0..200 {
            shift = mw.update(me + shift, held, std::iter::empty(), t);
        }
        assert!((shift.y - (clearance - 0.3)).abs() < 1e-9 && shift.x.abs() < 1e-12, "{shift:?}");
        for _ in 0..200 {
            shift = mw.update(me + shift, None, std::iter::empty(), t);
        }
        assert_eq!(shift, Vector2::zeros());
    }

    #[test]
    fn a_soft_start_ramps_within_the_limits_then_lets_go() {
        let s = Scenario::load("paper-part1", &[]).unwrap_or_else(|e| panic!("{e}"));
        let (lim, t) = (s.limits, s.period);
        let mut soft = SoftStart::default();
        // Not armed: untouched.
        assert_eq!(soft.limit(Command::new(3.0, -4.0), Command::zeros(), &lim, t), Command::new(3.0, -4.0));
        soft.arm();
        let want = Command::new(3.0, -4.0);
        let mut from = Command::zeros();
        let mut ticks = 0;
        while soft.armed() {
            let u = soft.limit(want, from, &lim, t);
            assert!((u.x - from.x).abs() <= lim.a_max * t + 1e-12 && (u.y - from.y).abs() <= lim.alpha_max * t + 1e-12);
            from = u;
            ticks += 1;
            assert!(ticks < 1000);
        }
        // 3 m/s at 2 m/s² takes 150 ticks (the last of them reaches the target, so it counts
        // as free), then RELEASE ticks on target in all.
        assert_eq!(from, want);
        assert!((149..=150).contains(&(ticks - SoftStart::RELEASE as usize)), "{ticks}");
        // A demand that keeps running away (a loop weaving under the limit) is let go once the
        // ramp for the first gap, GRACE ticks, and AT_WIDEST ticks at the widest are over.
        let runaway = |rate: f64| {
            let mut soft = SoftStart::default();
            soft.arm();
            let (mut from, mut ticks, mut fastest) = (Command::zeros(), 0, 0.0_f64);
            while soft.armed() {
                let u = soft.limit(from + Command::new(0.0, rate * lim.alpha_max * t), from, &lim, t);
                fastest = fastest.max((u.y - from.y).abs() / (lim.alpha_max * t));
                from = u;
                ticks += 1;
                assert!(ticks < 1000);
            }
            (ticks, fastest)
        };
        // Twice the limit: 52 ticks of the limit, widening by 1.2 a tick to 1.75 (4 ticks),
        // AT_WIDEST ticks there, then 1.75 · 1.2 = 2.1 > 2 reaches it (a step of the demand's
        // own 2) and lets go.
        let (ticks, fastest) = runaway(2.0);
        assert_eq!(ticks, 2 + SoftStart::GRACE as usize + 4 + SoftStart::AT_WIDEST as usize + 1, "{ticks}");
        assert!((fastest - 2.0).abs() < 1e-9, "{fastest}");
        // 1.5 times the limit: reached at 1.728 on the way to the widest, never faster.
        let (ticks, fastest) = runaway(1.5);
        assert!(ticks < 2 + SoftStart::GRACE as usize + 20, "{ticks}");
        assert!(fastest <= SoftStart::WIDEST + 1e-9, "{fastest}");
    }

    #[test]
    fn a_follower_in_formation_gives_way_only_while_the_formation_waits() {
        let s = Scenario::load("paper-part1", &[]).unwrap_or_else(|e| panic!("{e}"));
        let t = s.period;
        let slot = Vector2::new(2.0, 1.0);
        let own = Pose::new(2.0, 1.0, 0.0);
        // Another robot 0.75 m away on its left (inside d_s + 0.3 m = 0.9 m).
        let other = [Vector2::new(2.0, 1.75)];
        let run = |pace: f64, own: &Pose, others: &[Vector2<f64>], ticks: u32| {
            let mut rec = Recovery::new(&s);
            let mut last = slot;
            let mut moved: f64 = 0.0;
            for _ in 0..ticks {
                let w = rec.give_way(slot, own, pace, &Others::measured(others), t).point();
                moved = moved.max((w - last).norm());
                last = w;
            }
            (last - slot, moved)
        };
        // Formed (σ = 1), or waiting with nobody near: the slot itself, bit for bit.
        assert_eq!(run(1.0, &own, &other, 200).0, Vector2::zeros());
        assert_eq!(run(0.3, &own, &[Vector2::new(2.0, 2.0)], 200).0, Vector2::zeros());
        // Waiting: after 1 s the aimed point is GIVE_WAY from the slot, straight away from
        // the other robot, and it moved there at GIVE_WAY_RATE at most.
        let (shift, moved) = run(0.3, &own, &other, 100);
        assert!((shift - Vector2::new(0.0, -GIVE_WAY)).norm() < 1e-9, "{shift:?}");
        assert!(moved <= GIVE_WAY_RATE * t + 1e-12, "{moved}");
        // Halfway there it has moved 0.25 m (the rate bound, not a jump).
        let (half, _) = run(0.3, &own, &other, 25);
        assert!((half.norm() - 0.25).abs() < 1e-9, "{half:?}");
        // The follower held back (2 m from its slot) does not give way.
        let far = Pose::new(0.0, 1.0, 0.0);
        assert_eq!(run(0.3, &far, &[Vector2::new(0.0, 1.75)], 200).0, Vector2::zeros());
        // Once the formation stops waiting the shift goes back to zero.
        let mut rec = Recovery::new(&s);
        for _ in 0..100 {
            rec.give_way(slot, &own, 0.3, &Others::measured(&other), t).point();
        }
        for _ in 0..50 {
            rec.give_way(slot, &own, 1.0, &Others::measured(&other), t).point();
        }
        assert_eq!(rec.give_way(slot, &own, 1.0, &Others::measured(&other), t).point(), slot);
        // A follower that missed ticks starts again from its slot, not from a stale shift.
        for _ in 0..100 {
            rec.give_way(slot, &own, 0.3, &Others::measured(&other), t).point();
        }
        rec.forget();
        assert_eq!(rec.give_way(slot, &own, 1.0, &Others::measured(&other), t).point(), slot);
    }

    #[test]
    fn a_follower_in_formation_makes_way_for_a_follower_held_behind_it() {
        let s = Scenario::load("paper-part1", &[]).unwrap_or_else(|e| panic!("{e}"));
        let t = s.period;
        let slot = Vector2::new(0.0, 0.0);
        let own = Pose::new(0.0, 0.0, 0.0);
        // The leader, and a follower 4 m from the point it tracks, its way passing 0.3 m
        // from this one: 2 m off, beyond the radius of giving way to the nearest robot.
        let at = [Vector2::new(5.0, 5.0), Vector2::new(-2.0, 0.3)];
        let tracked = [Vector2::new(5.0, 5.0), Vector2::new(2.0, 0.3)];
        // The follower keeps to the point it aims at.
        let run = |pace: f64, lost: [bool; 2]| {
            let mut rec = Recovery::new(&s);
            let others = Others { at: &at, tracked: &tracked, lost: &lost };
            let mut me = own;
            for _ in 0..200 {
                let w = rec.give_way(slot, &me, pace, &others, t).point();
                me = Pose::new(w.x, w.y, 0.0);
            }
            me.xy() - slot
        };
        // The aimed point moves straight away from that way until it is two robots'
        // clearance (d_s + margin, no noise) plus MAKE_WAY_SLACK from it, whether the
        // formation waits or not.
        let clearance = s.ioaa.d_s + s.ioaa.margin + MAKE_WAY_SLACK;
        let shift = run(0.3, [false, false]);
        assert!((shift - Vector2::new(0.0, -(clearance - 0.3))).norm() < 1e-9, "{shift:?}");
        assert_eq!(run(1.0, [false, false]), shift);
        // The held follower lost (and nobody near): the slot itself.
        assert_eq!(run(0.3, [false, true]), Vector2::zeros());
        assert_eq!(run(1.0, [false, true]), Vector2::zeros());
        // Two held followers: the one farther from its point (6 m) passes 3 m off, the
        // nearer one's way is the one this follower stands in, and it is made way for.
        let at = [Vector2::new(5.0, 5.0), Vector2::new(-3.0, 3.0), Vector2::new(-2.0, 0.3)];
        let tracked = [Vector2::new(5.0, 5.0), Vector2::new(3.0, 3.0), Vector2::new(2.0, 0.3)];
        let mut rec = Recovery::new(&s);
        let others = Others { at: &at, tracked: &tracked, lost: &[false; 3] };
        let mut me = own;
        for _ in 0..200 {
            let w = rec.give_way(slot, &me, 1.0, &others, t).point();
            me = Pose::new(w.x, w.y, 0.0);
        }
        assert!((me.xy() - slot - shift).norm() < 1e-9, "{me:?}");
        // The leader is not made way for: far from its tracked point, it is not waited for.
        let mut rec = Recovery::new(&s);
        let ahead = [Vector2::new(-2.0, 0.3), Vector2::new(5.0, 5.0)];
        let others =
            Others { at: &ahead, tracked: &[Vector2::new(2.0, 0.3), Vector2::new(5.0, 5.0)], lost: &[false; 2] };
        let w = (0..200).map(|_| rec.give_way(slot, &own, 0.3, &others, t).point()).last();
        assert_eq!(w, Some(slot));
    }

    #[test]
    fn a_follower_not_in_formation_stands_aside_for_one_held_farther_back() {
        let s = Scenario::load("paper-part1", &[]).unwrap_or_else(|e| panic!("{e}"));
        let t = s.period;
        let slot = Vector2::new(0.0, 0.0);
        // This follower 1.2 m from its point; the other 4 m from its own, its way (no
        // obstacles: the straight line) passing 0.3 m from this one.
        let own = Pose::new(0.0, -1.2, 0.0);
        let at = [Vector2::new(5.0, 5.0), Vector2::new(-2.0, -0.9)];
        let tracked = [Vector2::new(5.0, 5.0), Vector2::new(2.0, -0.9)];
        let clearance = s.ioaa.d_s + s.ioaa.margin + MAKE_WAY_SLACK;
        let mut rec = Recovery::new(&s);
        let others = Others { at: &at, tracked: &tracked, lost: &[false; 2] };
        // It stands out of the way by what is missing of two robots' clearance, and once
        // there it stands where it is, though 1.7 m from its point.
        let aside = own.xy() + Vector2::new(0.0, -(clearance - 0.3));
        let w = rec.give_way(slot, &own, 1.0, &others, t);
        assert!(matches!(w, Aim::Stand(p) if (p - aside).norm() < 1e-12), "{w:?}");
        let there = Pose::new(aside.x, aside.y, 0.0);
        for _ in 0..100 {
            assert_eq!(rec.give_way(slot, &there, 1.0, &others, t), Aim::Stand(aside));
        }
        // Not for one held back less than STAND_ASIDE_MARGIN farther (1.5 m against 1.2), nor
        // for a lost one: it tracks its point (too far from it to make way).
        let nearer = [Vector2::new(5.0, 5.0), Vector2::new(-0.5, -0.9)];
        let tracked_nearer = [Vector2::new(5.0, 5.0), Vector2::new(1.0, -0.9)];
        for (at, tracked, lost) in [(&nearer, &tracked_nearer, [false; 2]), (&at, &tracked, [false, true])] {
            let mut rec = Recovery::new(&s);
            let others = Others { at, tracked, lost: &lost };
            assert_eq!(rec.give_way(slot, &own, 1.0, &others, t), Aim::Track(slot));
        }
        // A way that passes beyond two robots' clearance plus STAND_ASIDE_RANGE: no standing.
        let far = [Vector2::new(5.0, 5.0), Vector2::new(-2.0, 0.1)];
        let tracked_far = [Vector2::new(5.0, 5.0), Vector2::new(2.0, 0.1)];
        let mut rec = Recovery::new(&s);
        let others = Others { at: &far, tracked: &tracked_far, lost: &[false; 2] };
        assert!(1.3 > clearance + STAND_ASIDE_RANGE + 0.1);
        assert_eq!(rec.give_way(slot, &own, 1.0, &others, t), Aim::Track(slot));
    }

    #[test]
    fn a_follower_stands_aside_only_while_the_other_gets_nearer_its_point() {
        let s = Scenario::load("paper-part1", &[]).unwrap_or_else(|e| panic!("{e}"));
        let t = s.period;
        let slot = Vector2::new(0.0, 0.0);
        let own = Pose::new(0.0, -1.2, 0.0);
        let tracked = [Vector2::new(5.0, 5.0), Vector2::new(2.0, -0.9)];
        let lost = [false; 2];
        let stands = |w: Aim| matches!(w, Aim::Stand(_));
        let ticks = (STAND_ASIDE_PATIENCE / t).round() as usize;
        // The other, 4 m from its point with its way through this follower, stands still (held
        // by something else): this one stands aside for STAND_ASIDE_PATIENCE, then tracks its
        // point again, and stays refused while the other is held.
        let still = [Vector2::new(5.0, 5.0), Vector2::new(-2.0, -0.9)];
        let others = Others { at: &still, tracked: &tracked, lost: &lost };
        let mut rec = Recovery::new(&s);
        for i in 0..ticks {
            assert!(stands(rec.give_way(slot, &own, 1.0, &others, t)), "tick {i}");
        }
        for _ in 0..3 {
            rec.give_way(slot, &own, 1.0, &others, t);
        }
        for _ in 0..500 {
            assert_eq!(rec.give_way(slot, &own, 1.0, &others, t), Aim::Track(slot));
        }
        // Back within GIVE_WAY_FROM of its point, the other is no longer refused: held again,
        // it is stood aside for.
        let back = [Vector2::new(5.0, 5.0), Vector2::new(1.5, -0.9)];
        rec.give_way(slot, &own, 1.0, &Others { at: &back, tracked: &tracked, lost: &lost }, t);
        assert!(stands(rec.give_way(slot, &own, 1.0, &others, t)));
        // Getting nearer its point at 0.5 m/s (0.2 m every 0.4 s), it is stood aside for as
        // long as its way passes this follower: 3 s, beyond STAND_ASIDE_PATIENCE.
        let mut rec = Recovery::new(&s);
        for i in 0..300 {
            let at = [Vector2::new(5.0, 5.0), Vector2::new(-2.0 + 0.5 * t * i as f64, -0.9)];
            let others = Others { at: &at, tracked: &tracked, lost: &lost };
            assert!(stands(rec.give_way(slot, &own, 1.0, &others, t)), "tick {i}");
        }
        // Its point going away at 1 m/s (its way 0.01 m longer a tick): stood aside for until
        // the way is STAND_ASIDE_SLACK longer than it was, well within STAND_ASIDE_PATIENCE.
        let mut rec = Recovery::new(&s);
        let ticks = (STAND_ASIDE_SLACK / t).round() as usize;
        let standing = (0..ticks + 3)
            .take_while(|&i| {
                let away = [Vector2::new(5.0, 5.0), Vector2::new(2.0 + t * i as f64, -0.9)];
                stands(rec.give_way(slot, &own, 1.0, &Others { at: &still, tracked: &away, lost: &lost }, t))
            })
            .count();
        assert!((ticks - 1..=ticks + 1).contains(&standing), "{standing} ticks");
    }

    #[test]
    fn a_tracked_point_standing_still_keeps_its_heading() {
        // A point moving north, then standing still with µm steps either way (a slot held in
        // the corner of two discs): through_points gives headings that flip by π and ω_r of
        // ±314 rad/s; the follower's reference keeps the heading it had and ω_r = 0.
        let s = Scenario::load("paper-part1", &[]).unwrap_or_else(|e| panic!("{e}"));
        let mut rec = Recovery::new(&s);
        let t = s.period;
        let p = |y: f64| Vector2::new(1.0, y);
        let moving = rec.steady(through_points(p(0.0), p(0.01), p(0.02), t), 10.0);
        assert!((moving.pose.z - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        for j in 0..10 {
            let e = if j % 2 == 0 { 1e-6 } else { -1e-6 };
            let raw = through_points(p(0.02), p(0.02 + e), p(0.02), t);
            assert!(raw.input.y.abs() > 300.0, "{raw:?}");
            let r = rec.steady(raw, 10.0);
            assert_eq!((r.pose.z, r.input.y), (moving.pose.z, 0.0));
        }
        // A turn faster than the robot can follow is bounded.
        let sharp = rec.steady(through_points(p(0.0), p(0.01), Vector2::new(0.99, 0.01), t), 10.0);
        assert_eq!(sharp.input.y, 10.0);
    }

    #[test]
    fn a_follower_goes_round_the_leader_but_not_round_a_wall_of_robots() {
        // The slot 2 m ahead, no obstacle. One robot half-way (the leader, its slot beyond
        // it): the way round it is 0.55 m longer than the straight line, and it is taken. A
        // wall of five robots across the way: going round its end is 2.3 m longer, so the
        // follower aims straight at its slot (the tracking law's command) and the safety layer
        // holds it behind the wall until the robots move on.
        let s = Scenario::load("paper-part1", &[]).unwrap_or_else(|e| panic!("{e}"));
        let own = Pose::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let p = |y: f64| Vector2::new(0.0, y);
        let r = through_points(p(2.0), p(2.01), p(2.02), s.period);
        let u_lqr = Command::new(1.0, 0.0);
        let mut rec = Recovery::new(&s);
        let straight = rec.blend.mix(&own, &r, u_lqr, &rec.gains).0;
        let leader = rec.command(&own, &r, u_lqr, &[p(1.0)]);
        assert!(leader.y.abs() > 0.5, "round the leader: {leader:?}, straight on: {straight:?}");
        let wall: Vec<_> = (-2..=2).map(|i| Vector2::new(0.6 * f64::from(i), 1.0)).collect();
        assert_eq!(rec.command(&own, &r, u_lqr, &wall), straight);
    }

    #[test]
    fn a_brief_soft_start_lets_go_within_a_few_ticks_whatever_the_gap() {
        // A held tick (arm_brief) while the law's demand is 6 m/s and 20 rad/s away from the
        // applied command, re-armed every 7 ticks as a loaded machine's misses would: the
        // command reaches the demand within 30 ticks (sized from the gap it took 300).
        let s = Scenario::load("paper-part1", &[]).unwrap_or_else(|e| panic!("{e}"));
        let (lim, t) = (s.limits, s.period);
        let mut soft = SoftStart::default();
        let want = Command::new(-3.0, 10.0);
        let mut from = Command::new(3.0, -10.0);
        let mut reached = None;
        for k in 0..100 {
            if k % 7 == 0 {
                soft.arm_brief();
            }
            from = soft.limit(want, from, &lim, t);
            if from == want && reached.is_none() {
                reached = Some(k);
            }
        }
        let reached = reached.unwrap_or_else(|| panic!("never reached the demand: {from}"));
        assert!(reached < 30, "reached the demand after {reached} ticks");
    }

    #[test]
    fn a_follower_whose_leader_comes_back_starts_within_the_limits() {
        // f1 stands 1 m behind its slot (the plant braked it while the leader was away); the
        // leader is back at full speed. Its first commands ramp up within a_max and alpha_max.
        let s = Scenario::load("paper-part1", &[]).unwrap_or_else(|e| panic!("{e}"));
        let mut f = FollowerController::new(&s, 0);
        let mut leader = Pose::new(5.0, 5.0, 0.0);
        let slot = SlotState::at(crate::reference::Slot { l: s.followers[0].l, phi: s.followers[0].phi });
        let mut z = Pose::new(5.0 - 1.5 * 0.5 - 1.0, 5.0 + 1.5 * 0.866, 0.0);
        f.resume(&z, &leader);
        f.set_applied(Command::zeros(), Command::new(0.98, 0.0));
        let mut prev = Command::zeros();
        for _ in 0..100 {
            let view =
                LeaderView { z: leader, u: Command::new(0.98, 0.0), u_next: Command::new(0.98, 0.0), slot, pace: 1.0 };
            let u = f.step(&z, &view, &[], &[]).u;
            assert!((u.x - prev.x).abs() <= s.limits.a_max * s.period + 1e-9, "{prev} -> {u}");
            assert!((u.y - prev.y).abs() <= s.limits.alpha_max * s.period + 1e-9, "{prev} -> {u}");
            z = step(&z, &u, s.period);
            leader = step(&leader, &Command::new(0.98, 0.0), s.period);
            f.set_applied(u, Command::new(0.98, 0.0));
            prev = u;
        }
        assert!(prev.x > 0.98, "not catching up: {prev}");
    }

    #[test]
    fn route_aim_is_the_first_corner_or_a_point_along_the_way() {
        let p = [Vector2::new(0.0, 0.0), Vector2::new(2.0, 0.0), Vector2::new(2.0, 2.0)];
        assert_eq!(along(&p, 0.6), Vector2::new(2.0, 0.0));
        let q = [Vector2::new(0.0, 0.0), Vector2::new(0.2, 0.0), Vector2::new(0.2, 2.0)];
        assert!((along(&q, 0.6) - Vector2::new(0.2, 0.4)).norm() < 1e-12);
        assert_eq!(along(&q, 10.0), Vector2::new(0.2, 2.0));
    }

    #[test]
    fn the_formation_frame_is_the_leader_heading_until_it_swings_too_fast() {
        let s = Scenario::load("paper-part1", &[]).unwrap_or_else(|e| panic!("{e}"));
        let t = s.period;
        let mut rec = Recovery::new(&s);
        let (l_slot, omega_plan) = (6.0, 0.25);
        let cap = omega_plan + FRAME_SWING / l_slot;
        let at = |theta: f64, w: f64| [0.0, 1.0, 2.0].map(|j| Pose::new(j, 0.0, theta + j * w * t));
        // A leader turning within the bound: ψ is θ, bit for bit, at k, k+1 and k+2.
        let mut theta = 0.3;
        for _ in 0..200 {
            let l = at(theta, 0.3);
            assert_eq!(rec.frame(l, omega_plan, l_slot, 1.0, t, 1).map(|p| p.z), l.map(|p| p.z));
            theta += 0.3 * t;
        }
        // It swings 1.2 rad in a tick and then holds: ψ turns at most at the bound, its rate
        // changes a little a tick (no jump when the lag closes), and it closes on θ.
        theta += 1.2;
        let (mut psi, mut rate) = (theta - 1.2, 0.0_f64);
        for k in 0..600 {
            let next = rec.frame(at(theta, 0.0), omega_plan, l_slot, 1.0, t, 1)[0].z;
            let r = (next - psi) / t;
            assert!(r.abs() <= cap + 1e-9, "tick {k}: {r} rad/s against {cap}");
            assert!(k < 2 || (r - rate).abs() <= FRAME_GAIN * cap * t + 1e-9, "tick {k}: {rate} -> {r} rad/s");
            (psi, rate) = (next, r);
        }
        assert!((psi - theta).abs() < 1e-3, "{psi} against {theta}");
    }

    #[test]
    fn the_formation_frame_stands_still_while_the_formation_does() {
        let s = Scenario::load("paper-part1", &[]).unwrap_or_else(|e| panic!("{e}"));
        let t = s.period;
        let l_slot = 3.0;
        // The leader stands at its stopped reference and turns on the spot at 0.5 rad/s.
        let at = |theta: f64| [0, 1, 2].map(|j| Pose::new(1.0, 2.0, theta + 0.5 * f64::from(j) * t));
        let run = |pace: f64| {
            let mut rec = Recovery::new(&s);
            let start = rec.frame(at(0.0), 0.0, l_slot, 1.0, t, 1)[0].z;
            let mut theta = 0.0;
            let mut psi = start;
            for _ in 0..100 {
                theta += 0.5 * t;
                psi = rec.frame(at(theta), 0.0, l_slot, pace, t, 1)[0].z;
            }
            (psi - start, theta)
        };
        // Stopped (σ = 0): the frame does not turn at all; the leader has turned 0.5 rad.
        assert_eq!(run(0.0).0, 0.0);
        // At half of WAITING_PACE it turns at half the swing bound; from it on at the
        // whole bound (FRAME_SWING / l = 0.33 rad/s against the leader's 0.5).
        let bound = FRAME_SWING / l_slot;
        let (half, _) = run(0.5 * crate::pacing::WAITING_PACE);
        assert!((half - 0.5 * bound).abs() < 0.02 * bound, "{half} rad in 1 s against {}", 0.5 * bound);
        let (full, theta) = run(crate::pacing::WAITING_PACE);
        assert!((full - bound).abs() < 0.02 * bound && full < theta, "{full} rad in 1 s against {bound}");
        assert_eq!(run(1.0).0, full);
    }
}

//! Micro-benchmarks of the control core: one follower controller step (two EKF updates, the
//! Riccati solve and the gain), one EKF predict + update, the Riccati solvers alone, one IOAA
//! step of the leader, and one simulated tick of paper-part3.

use criterion::{Criterion, criterion_group, criterion_main};
use formation_core::controllers::{FollowerController, LeaderController};
use formation_core::model::{Command, Pose, jacobian_input, jacobian_state};
use formation_core::riccati::{solve_newton, solve_sda};
use formation_core::scenario::Scenario;
use formation_core::sim::Simulation;
use std::hint::black_box;

fn scenario() -> Scenario {
    match Scenario::load("paper-part3", &[]) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    }
}

fn follower_step(c: &mut Criterion) {
    let s = scenario();
    // Capture 400 real leader messages and measurements to replay.
    let mut sim = Simulation::new(&s);
    let mut leader = LeaderController::new(&s);
    let mut msgs = Vec::new();
    let mut zs = Vec::new();
    for k in 0..400 {
        let tick = sim.step();
        let z_l = tick.rows[0].truth;
        let out = leader.step(k, &z_l, &[], &[]);
        msgs.push(out.msg.view(0));
        zs.push(tick.rows[1].truth);
    }
    c.bench_function("follower controller step (2 EKF + Riccati + gain)", |b| {
        let mut f = FollowerController::new(&s, 0);
        let mut i = 0;
        b.iter(|| {
            let out = f.step(black_box(&zs[i]), black_box(&msgs[i]), &[], &[]);
            i = (i + 1) % msgs.len();
            if i == 0 {
                f = FollowerController::new(&s, 0);
            }
            black_box(out)
        })
    });
}

fn ekf(c: &mut Criterion) {
    use formation_core::ekf::Ekf;
    let s = scenario();
    // 400 real measurements (truth of f1) and the commands the plant applied, replayed.
    let mut sim = Simulation::new(&s);
    let mut zs = Vec::new();
    let mut us = Vec::new();
    for _ in 0..400 {
        let tick = sim.step();
        zs.push(tick.rows[1].truth);
        us.push(tick.rows[1].command);
    }
    let fresh = || Ekf::new(zs[0], s.observer_noise());
    c.bench_function("EKF update (eqs. 4, 6)", |b| {
        let mut e = fresh();
        let mut i = 0;
        b.iter(|| {
            e.update(black_box(&zs[i]));
            i = (i + 1) % zs.len();
            black_box(e.s)
        })
    });
    c.bench_function("EKF predict + update (eqs. 3-6)", |b| {
        let mut e = fresh();
        let mut i = 0;
        b.iter(|| {
            e.predict(black_box(&us[i]), s.period);
            e.update(black_box(&zs[i]));
            i = (i + 1) % zs.len();
            if i == 0 {
                e = fresh();
            }
            black_box(e.s)
        })
    });
}

fn ioaa(c: &mut Criterion) {
    use formation_core::ioaa::Ioaa;
    use formation_core::reference::Slot;
    use formation_core::sensor::scan;
    let s = scenario();
    let obstacles = s.obstacle_points();
    // The leader's true poses of the whole run of paper-part3 and the sensor's scans from them
    // (the obstacles come into range and the formation reshapes), replayed from tick 0.
    let mut sim = Simulation::new(&s);
    let mut poses = Vec::new();
    let mut scans = Vec::new();
    while !sim.done() {
        let tick = sim.step();
        let mut r = Vec::new();
        scan(&tick.rows[0].truth, &obstacles, s.ioaa.d_l, &mut r);
        poses.push(tick.rows[0].truth);
        scans.push(r);
    }
    let in_range = scans.iter().filter(|r| !r.is_empty()).count();
    assert!(in_range > 0, "paper-part3: no obstacle ever in range");
    let nominal: Vec<Slot> = s.followers.iter().map(|f| Slot { l: f.l, phi: f.phi }).collect();
    let fresh = || Ioaa::new(s.ioaa_config(), nominal.clone());
    // The plan is the leader's path from here on: the recorded poses (what the leader's
    // profile yields, without detour), called only when a new obstacle is latched.
    c.bench_function("IOAA step (paper-part3 run replayed)", |b| {
        let mut io = fresh();
        let mut k = 0usize;
        b.iter(|| {
            let n = io
                .step(k as u64, k as f64, 1.0, black_box(&poses[k]), black_box(&scans[k]), &mut || poses[k..].to_vec())
                .len();
            k += 1;
            if k == poses.len() {
                k = 0;
                io = fresh();
            }
            black_box(n)
        })
    });
}

fn riccati(c: &mut Criterion) {
    let (h, n) = scenario().lqr_weights();
    let s = Pose::new(0.0, 0.0, 0.4);
    let u = Command::new(0.98, -0.5);
    let a = jacobian_state(&s, &u, 0.01);
    let b = jacobian_input(&s, 0.01);
    c.bench_function("riccati SDA cold", |bn| bn.iter(|| black_box(solve_sda(black_box(&a), black_box(&b), &h, &n))));
    let mut th = 0.0f64;
    let mut k = solve_sda(&a, &b, &h, &n).map(|l| l.k).unwrap_or_default();
    c.bench_function("riccati warm Newton (heading moving 0.01 rad/tick)", |bn| {
        bn.iter(|| {
            th += 0.01;
            let s = Pose::new(0.0, 0.0, th.sin());
            let a = jacobian_state(&s, &u, 0.01);
            let b = jacobian_input(&s, 0.01);
            if let Some(sol) = solve_newton(&a, &b, &h, &n, k) {
                k = sol.k;
            }
            black_box(k)
        })
    });
}

fn sim_tick(c: &mut Criterion) {
    let s = scenario();
    c.bench_function("simulated tick of paper-part3 (3 robots, sensor, IOAA)", |b| {
        let mut sim = Simulation::new(&s);
        b.iter(|| {
            if sim.done() {
                sim = Simulation::new(&s);
            }
            black_box(sim.step().k)
        })
    });
}

fn safety(c: &mut Criterion) {
    use formation_core::safety::{SafetyFilter, SafetyParams, Surroundings};
    use formation_core::sensor::scan;
    let obstacles = [nalgebra::Vector2::new(2.0, 0.3), nalgebra::Vector2::new(3.0, -2.0)];
    let others = [nalgebra::Vector2::new(-1.0, 1.2), nalgebra::Vector2::new(-1.1, -1.3)];
    let mut f = SafetyFilter::new(SafetyParams::default(), 0.6, 0.01, 5.0, 10.0);
    let mut readings = Vec::new();
    // Heading for an obstacle 0.8 m ahead at 1 m/s: the filter has to act.
    let near = Pose::new(1.3, 0.1, 0.0);
    scan(&near, &obstacles, 4.0, &mut readings);
    let env = Surroundings { own: near, others: &others, scan: &readings };
    c.bench_function("safety filter, intervening (2 obstacles, 2 robots)", |b| {
        b.iter(|| black_box(f.filter(black_box(Command::new(1.0, 0.0)), &env)))
    });
    let mut far_readings = Vec::new();
    let far = Pose::new(-3.0, 0.0, 0.0);
    scan(&far, &obstacles, 4.0, &mut far_readings);
    let env_far = Surroundings { own: far, others: &others, scan: &far_readings };
    c.bench_function("safety filter, nominal safe (pass-through)", |b| {
        b.iter(|| black_box(f.filter(black_box(Command::new(1.0, 0.0)), &env_far)))
    });
}

criterion_group!(benches, follower_step, ekf, riccati, ioaa, sim_tick, safety);
criterion_main!(benches);

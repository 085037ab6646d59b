//! A restarted process takes up its predecessor's state from the flight log.

use anyhow::Context;
use formation_core::model::{Command, Pose};

/// Replays the ticks of the flight log at `log` through `ctrl` as the live loop would have fed
/// them (noise-free, the logged true poses are the measurements; the scan is the sensor's
/// function of them), and returns the last tick replayed. Lost robots are taken over too.
pub fn leader(
    ctrl: &mut formation_core::controllers::LeaderController,
    scenario: &formation_core::scenario::Scenario,
    log: &std::path::Path,
    lost: &mut [bool],
) -> anyhow::Result<Option<u64>> {
    let contents = crate::flightlog::read_log(log).with_context(|| format!("reading {}", log.display()))?;
    let obstacles = scenario.obstacle_points();
    let (mut readings, mut others) = (Vec::new(), Vec::new());
    let mut applied: Option<Command> = None;
    let mut last = None;
    for t in contents.ticks() {
        anyhow::ensure!(
            t.rows.len() == lost.len(),
            "{} has {} robots, the scenario {}",
            log.display(),
            t.rows.len(),
            lost.len()
        );
        for (r, l) in lost.iter_mut().enumerate().skip(1) {
            *l = t.lost.contains(&(r as u16));
            ctrl.set_lost(r - 1, *l);
        }
        let z = Pose::from(t.rows[0].truth);
        formation_core::sensor::scan(&z, &obstacles, scenario.ioaa.d_l, &mut readings);
        others.clear();
        others.extend(t.rows[1..].iter().map(|r| nalgebra::Vector2::new(r.truth[0], r.truth[1])));
        if let Some(u) = applied {
            ctrl.set_applied(u);
        }
        ctrl.step(t.tick, &z, &readings, &others);
        applied = Some(Command::new(t.rows[0].command[0], t.rows[0].command[1]));
        last = Some(t.tick);
    }
    Ok(last)
}

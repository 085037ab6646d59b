//! `formation top`: a live view of a running system, refreshed a few times a second, read from
//! the run's own services (it subscribes like any other process and never publishes, so the
//! 100 Hz loop does not notice it).

use anyhow::{Context, bail};
use formation_core::ioaa::IoaaMode;
use formation_ipc::messages::{LeaderState, MAX_ROBOTS, Record};
use formation_ipc::transport::{self, Reader, Timer, Topic};
use iceoryx2::prelude::*;
use ratatui::Frame;
use ratatui::layout::{Constraint, Layout};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Borders, Paragraph, Row, Table};
use std::time::{Duration, Instant};

/// What the view shows, gathered from the run's services.
#[derive(Debug, Clone)]
pub struct TopState {
    /// The run id.
    pub run_id: String,
    /// Robot names (leader, f1, …).
    pub names: Vec<String>,
    /// Latest record, if any.
    pub record: Option<Box<Record>>,
    /// Latest leader state, if any.
    pub leader: Option<Box<LeaderState>>,
    /// Ticks per second over the last refresh.
    pub tick_rate: f64,
    /// Per robot: deadline misses, rejected commands, ticks lost, restarts seen.
    pub misses: Vec<u64>,
    /// See `misses`.
    pub rejected: Vec<u64>,
    /// See `misses`.
    pub lost_ticks: Vec<u64>,
    /// Processes whose node is alive (by name).
    pub alive: Vec<String>,
    /// Per process name: restarts seen while watching (a new node under a name seen before).
    pub restarts: std::collections::BTreeMap<String, u64>,
    /// The loop closures of the last second (µs; `Record::closure_ns`), with when each came.
    pub closures: std::collections::VecDeque<(Instant, f64)>,
    /// A multi-host run's `[hosts]` (from its scenario), to show where each process runs.
    pub hosts: Option<formation_core::hosts::Hosts>,
}

impl TopState {
    /// p50 and p99 of the loop closures of the last second (µs), if there were any.
    pub fn closure_percentiles(&self) -> Option<(f64, f64)> {
        let mut v: Vec<f64> = self.closures.iter().map(|c| c.1).collect();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        (!v.is_empty()).then(|| (at(0.5), at(0.99)))
    }

    /// Each host of a multi-host run and whether its link is up, one line. The bridge of the
    /// host this namespace is on is up when its node is alive here; another host's link is up
    /// when every robot it runs sent its command of the newest tick (the commands come back
    /// over its bridge).
    pub fn hosts_line(&self) -> Option<String> {
        let hosts = self.hosts.as_ref()?;
        let record = self.record.as_ref();
        let parts = hosts.hosts.iter().map(|(name, h)| {
            let bridge = format!("bridge-{name}");
            let state = if self.alive.contains(&bridge) {
                "bridge up here".to_string()
            } else {
                let robots: Vec<usize> =
                    h.processes.iter().filter_map(|p| self.names.iter().position(|n| n == p)).collect();
                let arriving = record.is_some_and(|r| {
                    robots.iter().all(|&i| i < r.robots as usize && r.status[i] & (Record::MISSED | Record::LOST) == 0)
                });
                match (robots.is_empty(), arriving) {
                    (true, _) => "no robot, link not seen from here".to_string(),
                    (false, true) => "link up (its commands arrive)".to_string(),
                    (false, false) => "LINK DOWN? (its commands are missing)".to_string(),
                }
            };
            format!("{name} [{}]: {state}", h.processes.join(" "))
        });
        Some(format!("hosts: {}", parts.collect::<Vec<_>>().join(" · ")))
    }

    /// Keeps the loop closures of the last second before `now`.
    fn forget_closures(&mut self, now: Instant) {
        while self.closures.front().is_some_and(|c| now.duration_since(c.0) > Duration::from_secs(1)) {
            self.closures.pop_front();
        }
    }

    fn absorb(&mut self, r: &Record, now: Instant) {
        if r.flags & Record::HAS_CLOSURE != 0 {
            self.closures.push_back((now, r.closure_ns as f64 / 1e3));
        }
        let n = (r.robots as usize).min(MAX_ROBOTS);
        if self.names.len() != n {
            self.names = formation_core::scenario::robot_names(n.saturating_sub(1));
            self.misses = vec![0; n];
            self.rejected = vec![0; n];
            self.lost_ticks = vec![0; n];
        }
        for i in 0..n {
            let s = r.status[i];
            self.misses[i] += u64::from(s & Record::MISSED != 0);
            self.rejected[i] += u64::from(s & Record::REJECTED != 0);
            self.lost_ticks[i] += u64::from(s & Record::LOST != 0);
        }
    }
}

/// Draws one frame.
pub fn render(f: &mut Frame, s: &TopState) {
    let (tick, t) = s.record.as_ref().map_or((0, 0.0), |r| (r.tick, r.tick as f64 * 0.01));
    let mode = s.leader.as_ref().map_or("-".to_string(), |l| IoaaMode(l.mode).to_string());
    let restarts = |p: &str| s.restarts.get(p).copied().unwrap_or(0);
    let procs = ["plant", "sensor"].iter().map(|p| {
        let state = if s.alive.iter().any(|a| a == p) { "alive" } else { "gone" };
        match restarts(p) {
            0 => format!("{p}: {state}"),
            n => format!("{p}: {state} ({n} restarts)"),
        }
    });
    let closure = s.closure_percentiles().map_or("- (no tick with every command yet)".to_string(), |(p50, p99)| {
        format!("p50 {p50:.0} µs, p99 {p99:.0} µs over {} ticks", s.closures.len())
    });
    let head_text = vec![
        Line::from(format!(
            "run {}  tick {tick} (t ≈ {t:.2} s)  {:.0} ticks/s  IOAA: {mode}  {}",
            s.run_id,
            s.tick_rate,
            procs.collect::<Vec<_>>().join("  ")
        )),
        Line::from(format!("loop closure in the last second (measurement out → last command sent): {closure}")),
    ];
    let head_text = match s.hosts_line() {
        Some(h) => head_text.into_iter().chain([Line::from(h)]).collect(),
        None => head_text,
    };
    let head_rows = head_text.len() as u16 + 2;
    let [head, robots, shape, foot] = Layout::vertical([
        Constraint::Length(head_rows),
        Constraint::Min(5),
        Constraint::Length(6),
        Constraint::Length(1),
    ])
    .areas(f.area());
    f.render_widget(
        Paragraph::new(head_text).block(Block::default().borders(Borders::ALL).title(" formation top ")),
        head,
    );
    let rows = s.names.iter().enumerate().map(|(i, name)| {
        let (pose, dev, cmd, lost) = match &s.record {
            Some(r) if i < r.robots as usize => {
                let row = &r.rows[i];
                let p = row.truth;
                let c = &row.command;
                let dev = (p[0] - c.desired[0]).hypot(p[1] - c.desired[1]);
                (
                    format!("{:7.2} {:7.2} {:6.2}", p[0], p[1], p[2]),
                    format!("{dev:.3}"),
                    format!("{:5.2} {:6.2}", c.u[0], c.u[1]),
                    r.status[i] & Record::LOST != 0,
                )
            }
            _ => ("-".into(), "-".into(), "-".into(), false),
        };
        let state = if lost {
            "LOST"
        } else if s.alive.iter().any(|a| a == name) {
            "alive"
        } else {
            "gone"
        };
        let style = if lost || state == "gone" { Style::default().fg(Color::Red) } else { Style::default() };
        Row::new(vec![
            name.clone(),
            state.to_string(),
            pose,
            dev,
            cmd,
            s.misses.get(i).copied().unwrap_or(0).to_string(),
            s.rejected.get(i).copied().unwrap_or(0).to_string(),
            s.lost_ticks.get(i).copied().unwrap_or(0).to_string(),
            restarts(name).to_string(),
        ])
        .style(style)
    });
    let table = Table::new(
        rows,
        [
            Constraint::Length(7),
            Constraint::Length(6),
            Constraint::Length(24),
            Constraint::Length(9),
            Constraint::Length(18),
            Constraint::Length(7),
            Constraint::Length(9),
            Constraint::Length(6),
            Constraint::Length(8),
        ],
    )
    .header(
        Row::new(vec![
            "robot",
            "state",
            "x (m)   y (m)  θ (rad)",
            "dev (m)",
            "v (m/s) ω (rad/s)",
            "missed",
            "rejected",
            "lost",
            "restarts",
        ])
        .style(Style::default().add_modifier(Modifier::BOLD)),
    )
    .block(Block::default().borders(Borders::ALL).title(" robots (true pose, formation error, applied command) "));
    f.render_widget(table, robots);
    let shape_lines: Vec<Line> = match &s.leader {
        Some(l) => (0..(l.followers as usize).min(4))
            .map(|i| {
                let w = &l.slots[i];
                Line::from(format!(
                    "f{}: l = {:.3} m (target {:.3})   φ = {:.3} rad (target {:.3})",
                    i + 1,
                    w.l,
                    w.target_l,
                    w.phi,
                    w.target_phi
                ))
            })
            .collect(),
        None => vec![Line::from("no leader state yet")],
    };
    f.render_widget(
        Paragraph::new(shape_lines).block(Block::default().borders(Borders::ALL).title(" formation shape (φ, l) ")),
        shape,
    );
    f.render_widget(Paragraph::new("q or Ctrl-C: quit"), foot);
}

/// The run to attach to: `run_id`, or the only one running.
pub fn pick_run(run_id: Option<&str>) -> anyhow::Result<String> {
    if let Some(id) = run_id {
        transport::check_run_id(id)?;
        if !transport::root_dir(id).exists() {
            bail!("no run {id} is running (nothing under {})", transport::root_dir(id).display());
        }
        return Ok(id.to_string());
    }
    let mut ids: Vec<String> = std::fs::read_dir(transport::RUN_ROOT)
        .map(|rd| {
            rd.flatten().filter(|e| e.path().is_dir()).map(|e| e.file_name().to_string_lossy().to_string()).collect()
        })
        .unwrap_or_default();
    ids.sort();
    match ids.len() {
        0 => bail!("no run is running (nothing under {})", transport::RUN_ROOT),
        1 => Ok(ids.remove(0)),
        _ => bail!("{} runs are running ({}); name one: formation top RUN_ID", ids.len(), ids.join(", ")),
    }
}

/// Attaches to `run_id` and shows it until q / Ctrl-C; with `once`, prints one text frame
/// after `once` of watching and returns.
pub fn top(run_id: &str, once: Option<Duration>, hosts: Option<formation_core::hosts::Hosts>) -> anyhow::Result<()> {
    let config = transport::config(run_id)?;
    let node = transport::node(&config, &format!("top-{}", std::process::id()))?;
    // Read on the timer, never woken: top adds no listener for the plant or the leader to notify.
    let records = Reader::<Record>::attach(&node, &Topic::Record).context("attaching to the run's records")?;
    // A host where no process reads the leader state (its leader and followers elsewhere) has none.
    let leader = match Reader::<LeaderState>::attach(&node, &Topic::Leader) {
        Err(e) if e.is_missing() => None,
        r => Some(r.context("attaching to the leader state")?),
    };
    let timer = Timer::new()?;
    timer.every(Duration::from_millis(200))?;
    let ws = transport::waitset()?;
    let _g = transport::attach(&ws, "timer", &timer)?;
    let mut s = TopState {
        run_id: run_id.to_string(),
        names: Vec::new(),
        record: None,
        leader: None,
        tick_rate: 0.0,
        misses: Vec::new(),
        rejected: Vec::new(),
        lost_ticks: Vec::new(),
        alive: Vec::new(),
        restarts: Default::default(),
        closures: Default::default(),
        hosts,
    };
    // Every node seen per process name: a second one under a name is a restart.
    let mut nodes: std::collections::HashMap<String, std::collections::HashSet<iceoryx2::identifiers::UniqueNodeId>> =
        Default::default();
    let mut last = (Instant::now(), None::<u64>);
    let start = Instant::now();
    let mut buf = Box::new(Record::ZERO);
    let mut lbuf = Box::new(LeaderState::ZERO);
    let mut refresh = |s: &mut TopState| -> anyhow::Result<()> {
        timer.ack();
        let now = Instant::now();
        records.for_each_into(&mut buf, |r| s.absorb(r, now))?;
        s.forget_closures(now);
        if buf.robots > 0 {
            s.record = Some(buf.clone());
        }
        if let Some(leader) = &leader
            && leader.latest(&mut lbuf)?
        {
            s.leader = Some(lbuf.clone());
        }
        if let (Some(prev), Some(r)) = (last.1, &s.record) {
            let dt = now.duration_since(last.0).as_secs_f64();
            if dt > 0.0 {
                s.tick_rate = (r.tick.saturating_sub(prev)) as f64 / dt;
            }
        }
        last = (now, s.record.as_ref().map(|r| r.tick));
        s.alive.clear();
        let _ = Node::<transport::Ipc>::list(&config, |state| {
            if let NodeState::Alive(v) = state {
                use iceoryx2::node::NodeView;
                if let Some(d) = v.details() {
                    let name = d.name().to_string();
                    let seen = nodes.entry(name.clone()).or_default();
                    if seen.insert(*v.id()) && seen.len() > 1 {
                        *s.restarts.entry(name.clone()).or_default() += 1;
                    }
                    s.alive.push(name);
                }
            }
            CallbackProgression::Continue
        });
        Ok(())
    };
    if let Some(watch) = once {
        let mut failure = None;
        transport::wait_and_process(&ws, "top", |_| {
            if let Err(e) = refresh(&mut s) {
                failure = Some(e);
                return CallbackProgression::Stop;
            }
            if start.elapsed() >= watch { CallbackProgression::Stop } else { CallbackProgression::Continue }
        })?;
        if let Some(e) = failure {
            return Err(e);
        }
        let backend = ratatui::backend::TestBackend::new(120, 24);
        let mut term = ratatui::Terminal::new(backend).context("test terminal")?;
        term.draw(|f| render(f, &s)).context("drawing")?;
        let buffer = term.backend().buffer().clone();
        for y in 0..buffer.area.height {
            let line: String = (0..buffer.area.width).map(|x| buffer[(x, y)].symbol().to_string()).collect();
            println!("{}", line.trim_end());
        }
        return Ok(());
    }
    let mut term = ratatui::init();
    let mut failure = None;
    let r = transport::wait_and_process(&ws, "top", |_| {
        use ratatui::crossterm::event::{self, Event, KeyCode, KeyModifiers};
        if let Err(e) = refresh(&mut s) {
            failure = Some(e);
            return CallbackProgression::Stop;
        }
        if let Err(e) = term.draw(|f| render(f, &s)) {
            failure = Some(e.into());
            return CallbackProgression::Stop;
        }
        while event::poll(Duration::ZERO).unwrap_or(false) {
            if let Ok(Event::Key(k)) = event::read() {
                let ctrl_c = k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL);
                if k.code == KeyCode::Char('q') || ctrl_c {
                    return CallbackProgression::Stop;
                }
            }
        }
        CallbackProgression::Continue
    });
    ratatui::restore();
    r?;
    failure.map_or(Ok(()), Err)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Host a runs the plant, the sensor, the leader and f1; host b runs f2.
    fn hosts() -> formation_core::hosts::Hosts {
        use formation_core::hosts::{Host, Hosts};
        let host = |processes: &[&str]| Host {
            processes: processes.iter().map(|p| p.to_string()).collect(),
            listen: vec![],
            connect: vec![],
            cert: "c.pem".into(),
            key: "c.key".into(),
        };
        let hosts = [("a", host(&["plant", "sensor", "leader", "f1"])), ("b", host(&["f2"]))];
        Hosts {
            ca: "ca.pem".into(),
            scouting: false,
            lease_ms: 1000,
            hosts: hosts.into_iter().map(|(n, h)| (n.to_string(), h)).collect(),
        }
    }

    fn state() -> TopState {
        let mut record = Box::new(Record::ZERO);
        record.robots = 3;
        TopState {
            run_id: "r".into(),
            names: formation_core::scenario::robot_names(2),
            record: Some(record),
            leader: None,
            tick_rate: 100.0,
            misses: vec![0; 3],
            rejected: vec![0; 3],
            lost_ticks: vec![0; 3],
            alive: vec!["plant".into(), "bridge-a".into()],
            restarts: Default::default(),
            closures: Default::default(),
            hosts: Some(hosts()),
        }
    }

    #[test]
    fn the_hosts_line_says_where_each_process_runs_and_whose_link_is_up() {
        let mut s = state();
        let line = s.hosts_line().unwrap_or_default();
        assert!(line.contains("a [plant sensor leader f1]: bridge up here"), "{line}");
        assert!(line.contains("b [f2]: link up (its commands arrive)"), "{line}");
        if let Some(r) = s.record.as_mut() {
            r.status[2] = Record::MISSED;
        }
        s.alive.clear();
        let line = s.hosts_line().unwrap_or_default();
        assert!(line.contains("b [f2]: LINK DOWN?"), "{line}");
        assert!(!line.contains("bridge up here"), "{line}");
    }

    #[test]
    fn the_loop_closure_percentiles_are_of_the_last_second() {
        let mut s = state();
        let t0 = Instant::now();
        for (i, us) in [100.0, 200.0, 300.0, 5000.0].into_iter().enumerate() {
            let mut r = Record::ZERO;
            r.robots = 3;
            r.flags = Record::HAS_CLOSURE;
            r.closure_ns = (us * 1e3) as i64;
            s.absorb(&r, t0 + Duration::from_millis(400 * i as u64));
        }
        // At 1.3 s the first (at 0 s) is more than a second old.
        s.forget_closures(t0 + Duration::from_millis(1300));
        assert_eq!(s.closures.len(), 3);
        assert_eq!(s.closure_percentiles(), Some((300.0, 5000.0)));
        let backend = ratatui::backend::TestBackend::new(120, 24);
        let mut term = ratatui::Terminal::new(backend).unwrap_or_else(|e| panic!("{e}"));
        term.draw(|f| render(f, &s)).unwrap_or_else(|e| panic!("{e}"));
        let b = term.backend().buffer().clone();
        let screen: String = (0..b.area.height)
            .map(|y| (0..b.area.width).map(|x| b[(x, y)].symbol().to_string()).collect::<String>() + "\n")
            .collect();
        assert!(screen.contains("p50 300 µs, p99 5000 µs over 3 ticks"), "{screen}");
        assert!(screen.contains("hosts: a [plant sensor leader f1]"), "{screen}");
    }
}

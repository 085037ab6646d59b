//! The figures: `formation sim` draws them, `formation plot` redraws them (PNG or SVG).

use crate::util::{Scratch, exclusive, formation, text};
use std::path::Path;

/// The figure files, and the size of those whose size is fixed (launch/src/plot/mod.rs).
const FIGURES: [(&str, Option<(u32, u32)>); 6] = [
    ("trajectories", None),
    ("estimation_errors", Some((1200, 900))),
    ("deviations", Some((1200, 700))),
    ("deviations_log", Some((1200, 700))),
    ("shape", Some((1200, 900))),
    ("distances", Some((1200, 900))),
];

/// `trajectories` keeps its long side and follows the data's aspect with the other, within this.
const TRAJECTORIES_LONG: u32 = 1200;
const TRAJECTORIES_MIN: u32 = 760;

fn assert_size(name: &str, (w, h): (u32, u32), what: &str) {
    match FIGURES.iter().find(|f| f.0 == name).and_then(|f| f.1) {
        Some(expected) => assert_eq!((w, h), expected, "{what}"),
        None => {
            assert_eq!(w.max(h), TRAJECTORIES_LONG, "{what}: {w}x{h}");
            assert!(w.min(h) >= TRAJECTORIES_MIN, "{what}: {w}x{h}");
        }
    }
}

/// Decodes the whole PNG at `path` and returns its size.
fn png_size(path: &Path) -> (u32, u32) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap_or_else(|e| panic!("{}: not a PNG: {e}", path.display()));
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap_or_else(|e| panic!("{}: does not decode: {e}", path.display()));
    assert!(buf.iter().any(|&b| b != 255), "{}: blank", path.display());
    (info.width, info.height)
}

/// Checks the SVG at `path` looks like one (an `<svg>` root with width and height, closed, with
/// text and paths) and returns its size.
fn svg_size(path: &Path) -> (u32, u32) {
    let s = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(s.starts_with("<svg ") && s.trim_end().ends_with("</svg>"), "{}: not an SVG document", path.display());
    let head = &s[..s.find('>').expect("end of the <svg> tag")];
    let attr = |name: &str| -> u32 {
        let at = head.find(&format!(" {name}=\"")).unwrap_or_else(|| panic!("{}: no {name}", path.display()));
        let rest = &head[at + name.len() + 3..];
        rest[..rest.find('"').expect("closing quote")].parse().expect("a number")
    };
    assert_eq!(s.matches("<text").count(), s.matches("</text>").count(), "{}: unbalanced <text>", path.display());
    assert!(
        s.contains("<text") && (s.contains("<polyline") || s.contains("<path")),
        "{}: nothing drawn",
        path.display()
    );
    (attr("width"), attr("height"))
}

/// The embedded scenarios, as `formation scenarios` lists them.
fn embedded() -> Vec<String> {
    let o = formation(&["scenarios"]);
    assert!(o.status.success(), "{}", text(&o));
    String::from_utf8_lossy(&o.stdout).lines().filter_map(|l| l.split_whitespace().next().map(String::from)).collect()
}

/// `formation sim NAME --out DIR` for 4 s (a leader switch, if any, moved to 2 s so it happens).
fn short_sim(name: &str, out: &Path, extra: &[&str]) -> std::process::Output {
    let show = formation(&["scenarios", "show", name]);
    let mut args = vec!["sim", name, "--out", out.to_str().unwrap(), "--quiet", "--set", "duration=4"];
    if String::from_utf8_lossy(&show.stdout).contains("[leader.switch]") {
        args.extend(["--set", "leader.switch.at=2"]);
    }
    args.extend(extra);
    formation(&args)
}

#[test]
fn sim_draws_every_figure_for_every_embedded_scenario() {
    // Busy on a core for seconds: never beside a realtime run (see `exclusive`).
    let _x = exclusive();
    let dir = Scratch::new("figures");
    let names = embedded();
    assert_eq!(names.len(), 9, "{names:?}");
    for name in &names {
        let out = dir.path().join(name);
        let o = short_sim(name, &out, &[]);
        assert!(o.status.success(), "{name}: {}", text(&o));
        assert!(o.stderr.is_empty(), "{name}: {}", text(&o));
        assert!(out.join("scenario.toml").exists(), "{name}: no scenario.toml");
        for (figure, _) in FIGURES {
            let path = out.join(format!("{figure}.png"));
            assert_size(figure, png_size(&path), &format!("{name}/{figure}.png"));
        }
    }
}

#[test]
fn plot_redraws_a_run_directory_as_svg_elsewhere() {
    // Busy on a core for seconds: never beside a realtime run (see `exclusive`).
    let _x = exclusive();
    let dir = Scratch::new("plot-svg");
    let run = dir.path().join("run");
    let o = short_sim("branch-b4", &run, &["--no-plots"]);
    assert!(o.status.success(), "{}", text(&o));
    let pngs =
        std::fs::read_dir(&run).unwrap().filter(|e| e.as_ref().unwrap().path().extension() == Some("png".as_ref()));
    assert_eq!(pngs.count(), 0, "--no-plots drew figures");

    let svg = dir.path().join("svg");
    let o = formation(&["plot", run.to_str().unwrap(), "--out", svg.to_str().unwrap(), "--format", "svg"]);
    assert!(o.status.success(), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    for (figure, _) in FIGURES {
        let path = svg.join(format!("{figure}.svg"));
        let size = svg_size(&path);
        assert_size(figure, size, &format!("{figure}.svg"));
        assert!(stdout.contains(&format!("{figure}.svg ({}x{})", size.0, size.1)), "{stdout}");
    }

    // The default: PNG into the run directory itself.
    let o = formation(&["plot", run.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    for (figure, _) in FIGURES {
        assert_size(figure, png_size(&run.join(format!("{figure}.png"))), figure);
    }
}

#[test]
fn plot_of_a_missing_or_incomplete_run_directory_exits_2() {
    // Busy on a core for seconds: never beside a realtime run (see `exclusive`).
    let _x = exclusive();
    let dir = Scratch::new("plot-bad");
    let missing = dir.path().join("nope");
    let o = formation(&["plot", missing.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains(missing.to_str().unwrap()), "{}", text(&o));

    let run = dir.path().join("run");
    let o = short_sim("paper-part1", &run, &["--no-plots"]);
    assert!(o.status.success(), "{}", text(&o));
    std::fs::write(run.join("trajectory.csv"), "t,robot\n").unwrap();
    let o = formation(&["plot", run.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("trajectory.csv"), "{}", text(&o));

    std::fs::remove_file(run.join("scenario.toml")).unwrap();
    let o = formation(&["plot", run.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("scenario.toml"), "{}", text(&o));
}

#[test]
fn sim_warns_but_succeeds_when_a_figure_cannot_be_written() {
    // Busy on a core for seconds: never beside a realtime run (see `exclusive`).
    let _x = exclusive();
    let dir = Scratch::new("plot-fails");
    let out = dir.path().join("run");
    // A directory where a figure should go: the PNG cannot be written.
    std::fs::create_dir_all(out.join("shape.png")).unwrap();
    let o = short_sim("paper-part1", &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("warning") && err.contains("shape.png"), "{}", text(&o));
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 3 * 401);
    assert!(out.join("summary.json").exists() && out.join("scenario.toml").exists());
}

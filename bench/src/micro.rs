//! `--micro`: the criterion benches of `formation-core` (`benches/control.rs`) and `formation-log`
//! (`benches/flightlog.rs`), run through `cargo bench` in the workspace this binary was built
//! from, and their figures read back from criterion's `estimates.json` files.

use serde_json::Value;
use std::collections::BTreeMap;
use std::os::fd::AsFd;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::SystemTime;

/// The workspace this binary was built from.
fn workspace() -> PathBuf {
    let bench_crate = Path::new(env!("CARGO_MANIFEST_DIR"));
    bench_crate.parent().unwrap_or(bench_crate).to_path_buf()
}

/// Runs the criterion benches; returns benchmark → mean ns per call, and why there are no
/// figures if there are none (no cargo, no sources, a failed run): that is not an error.
pub fn run(bin_dir: &Path, quick: bool) -> (BTreeMap<String, f64>, Option<String>) {
    match try_run(bin_dir, quick) {
        Ok(m) if m.is_empty() => (m, Some("cargo bench wrote no criterion estimates".to_string())),
        Ok(m) => (m, None),
        Err(e) => (BTreeMap::new(), Some(format!("{e:#}"))),
    }
}

fn try_run(bin_dir: &Path, quick: bool) -> anyhow::Result<BTreeMap<String, f64>> {
    let ws = workspace();
    for f in ["Cargo.toml", "shared/core/benches/control.rs", "shared/log/benches/flightlog.rs"] {
        anyhow::ensure!(ws.join(f).exists(), "{} is missing (the sources are not here)", ws.join(f).display());
    }
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    // The binaries live in <target>/release: build the benches into the same target dir, so the
    // release artefacts are reused (the bench profile inherits release).
    let target = match bin_dir.file_name().and_then(|n| n.to_str()) {
        Some("release" | "debug") => bin_dir.parent().map(Path::to_path_buf),
        _ => None,
    };
    let (warm, measure) = if quick { ("0.5", "1") } else { ("1", "3") };
    let started = SystemTime::now();
    let mut cmd = Command::new(&cargo);
    cmd.current_dir(&ws).args([
        "bench",
        "-p",
        "formation-core",
        "-p",
        "formation-log",
        "--bench",
        "control",
        "--bench",
        "flightlog",
    ]);
    cmd.args(["--", "--warm-up-time", warm, "--measurement-time", measure, "--noplot"]);
    if let Some(t) = &target {
        cmd.env("CARGO_TARGET_DIR", t);
    }
    eprintln!("  in {}: {cmd:?}", ws.display());
    // cargo's progress and criterion's report go to stderr as progress; the figures are read
    // back from criterion's files below.
    let stderr = std::io::stderr().as_fd().try_clone_to_owned().map_err(|e| anyhow::anyhow!("stderr: {e}"))?;
    let status = cmd
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::from(stderr))
        .status()
        .map_err(|e| anyhow::anyhow!("running {cargo:?}: {e}"))?;
    anyhow::ensure!(status.success(), "cargo bench failed ({status}; its output is above)");
    let root = target.unwrap_or_else(|| ws.join("target")).join("criterion");
    let mut found = BTreeMap::new();
    collect(&root, started, &mut found)?;
    Ok(found)
}

/// Every `new/estimates.json` under `dir` written since `since`, by its benchmark's full id.
fn collect(dir: &Path, since: SystemTime, out: &mut BTreeMap<String, f64>) -> anyhow::Result<()> {
    let rd = std::fs::read_dir(dir).map_err(|e| anyhow::anyhow!("reading {}: {e}", dir.display()))?;
    for e in rd.flatten() {
        let p = e.path();
        if !p.is_dir() {
            continue;
        }
        if p.file_name().is_some_and(|n| n == "new") {
            if let Some((id, ns)) = estimate(&p, since) {
                out.insert(id, ns);
            }
        } else {
            collect(&p, since, out)?;
        }
    }
    Ok(())
}

/// The full id and mean (ns) of the benchmark whose criterion output is in `new`, if written
/// since `since`.
fn estimate(new: &Path, since: SystemTime) -> Option<(String, f64)> {
    let est = new.join("estimates.json");
    if std::fs::metadata(&est).ok()?.modified().ok()? < since {
        return None;
    }
    let bench: Value = serde_json::from_str(&std::fs::read_to_string(new.join("benchmark.json")).ok()?).ok()?;
    let e: Value = serde_json::from_str(&std::fs::read_to_string(&est).ok()?).ok()?;
    Some((bench["full_id"].as_str()?.to_string(), e["mean"]["point_estimate"].as_f64()?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_criterion_output_newer_than_the_start() {
        let dir = std::env::temp_dir().join(format!("formation-bench-micro-test-{}", std::process::id()));
        let new = dir.join("group").join("bench").join("new");
        std::fs::create_dir_all(&new).unwrap();
        let since = SystemTime::now() - std::time::Duration::from_secs(5);
        std::fs::write(new.join("benchmark.json"), r#"{"full_id":"group/bench"}"#).unwrap();
        std::fs::write(new.join("estimates.json"), r#"{"mean":{"point_estimate":1234.5}}"#).unwrap();
        let mut m = BTreeMap::new();
        collect(&dir, since, &mut m).unwrap();
        assert_eq!(m.get("group/bench"), Some(&1234.5));
        let mut later = BTreeMap::new();
        collect(&dir, SystemTime::now() + std::time::Duration::from_secs(60), &mut later).unwrap();
        assert!(later.is_empty(), "{later:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

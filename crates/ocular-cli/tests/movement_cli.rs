//! `ocular eval --task` and `ocular analyze` end to end.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use std::path::PathBuf;
use std::process::Command;

fn ocular() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ocular"))
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ocular-movement-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn json(p: PathBuf) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap()
}

/// The controller on two saccade episodes: the metrics, figures and the
/// task's accuracy; then `ocular analyze` on the written trajectory finds
/// the first episode's saccades again.
#[test]
fn eval_task_writes_the_metrics_and_analyze_reads_its_trajectory() {
    let out = scratch("saccade");
    let o = ocular()
        .args([
            "eval",
            "--task",
            "saccade",
            "--policy",
            "controller:fixation",
        ])
        .args(["--episodes", "2", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "saccades.json",
        "listing.json",
        "hering.json",
        "pursuit.json",
        "vergence.json",
        "summary.json",
        "task.json",
        "main_sequence.png",
        "listing.png",
        "trajectory.csv",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let task = json(out.join("task.json"));
    let dev = task["accuracy"]["deviation_deg"]["mean"].as_f64().unwrap();
    assert!(dev > 0.0 && dev < 0.5, "{dev}");
    let saccades = json(out.join("saccades.json"));
    let n = saccades.as_array().unwrap().len();
    assert!(n >= 8, "{n} saccades in two 2 s episodes");
    let thickness = task["analysis"]["right"]["listing_thickness_deg"]
        .as_f64()
        .unwrap();
    assert!(thickness < 1.0, "Listing's plane {thickness}° thick");

    let again = scratch("analyze");
    let o = ocular()
        .args(["analyze", "--trajectory"])
        .arg(out.join("trajectory.csv"))
        .arg("--out")
        .arg(&again)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let first = json(again.join("saccades.json"));
    let m = first.as_array().unwrap().len();
    assert!(m >= 4 && m < n, "{m} of {n}");
}

/// A trajectory without the markers' columns is an error naming one, and
/// nothing is written.
#[test]
fn analyze_names_a_missing_column_and_writes_nothing() {
    let csv = scratch("bad.csv");
    std::fs::write(&csv, "time,REye.x\n0,0\n0.001,0\n0.002,0\n").unwrap();
    let out = scratch("bad-out");
    let o = ocular()
        .args(["analyze", "--trajectory"])
        .arg(&csv)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("REye.y") || err.contains("column"), "{err}");
    assert!(!out.exists());
}

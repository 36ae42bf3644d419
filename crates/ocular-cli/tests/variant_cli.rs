//! `--variant` end to end: the written model is the variant, bit for bit,
//! and bad specs are clear errors that write nothing.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use std::path::PathBuf;
use std::process::Command;

fn ocular() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ocular"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ocular-variant-test-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn golden(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../ocular-sim/tests/golden")
        .join(name)
}

const SPECS: [&str; 4] = [
    "cn6:right",
    "recess:rMR:5",
    "resect:rLR:6",
    "weaken:lSO:0.4",
];

#[test]
fn the_written_model_simulates_as_the_variant_bit_for_bit() {
    let osim = tmp("edited.osim");
    let mut cmd = ocular();
    cmd.args(["model", "--write"]).arg(&osim);
    for s in SPECS {
        cmd.args(["--variant", s]);
    }
    let o = cmd.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary = String::from_utf8_lossy(&o.stdout);
    assert!(summary.contains("palsied"), "{summary}");

    let exc = golden("bang_bang.excitations.csv");
    let (a, b, c) = (tmp("a.csv"), tmp("b.csv"), tmp("c.csv"));
    let run = |extra: &[&str], out: &PathBuf| {
        let o = ocular()
            .args(["simulate", "--excitations"])
            .arg(&exc)
            .arg("--out")
            .arg(out)
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read_to_string(out).unwrap()
    };
    let mut with_specs = Vec::new();
    for s in SPECS {
        with_specs.extend(["--variant", s]);
    }
    let from_file = run(&["--model", osim.to_str().unwrap()], &a);
    let from_specs = run(&with_specs, &b);
    let healthy = run(&[], &c);
    assert_eq!(from_file, from_specs);
    assert_ne!(from_file, healthy);
}

#[test]
fn bad_specs_are_errors_naming_the_spec_and_write_nothing() {
    let exc = golden("pulse_step.excitations.csv");
    for (spec, says) in [
        ("weaken:rLR:0", "positive"),
        ("weaken:rQQ:0.5", "no muscle 'rQQ'"),
        ("recess:rMR:11", "equator"),
        ("palsy", "expected"),
        ("cn6:up", "right or left"),
    ] {
        let out = tmp(&format!("bad-{}.csv", spec.replace(':', "_")));
        let o = ocular()
            .args(["simulate", "--excitations"])
            .arg(&exc)
            .arg("--out")
            .arg(&out)
            .args(["--variant", spec])
            .output()
            .unwrap();
        assert!(!o.status.success(), "{spec}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(&format!("'{spec}'")), "{spec}: {err}");
        assert!(err.contains(says), "{spec}: {err}");
        assert!(!out.exists(), "{spec}");
        let written = tmp(&format!("bad-{}.osim", spec.replace(':', "_")));
        let o = ocular()
            .args(["model", "--variant", spec, "--write"])
            .arg(&written)
            .output()
            .unwrap();
        assert!(!o.status.success());
        assert!(!written.exists(), "{spec}");
    }
}

#[test]
fn the_hess_chart_is_flat_on_a_healthy_plant_and_shows_an_abducens_palsy() {
    use ocular_cli::hess::{chart, Side};
    use std::sync::Arc;
    let policy = ocular_rl::Policy::load("controller:fixation").unwrap();
    let healthy = Arc::new(ocular_cli::load_model(None, &[]).unwrap());
    let flat = chart(&healthy, &healthy, &policy, &[15.0], 1.0).unwrap();
    assert_eq!(flat.len(), 18);
    for p in &flat {
        assert!(p.deviation_pd.iter().all(|d| d.abs() < 0.1), "{p:?}");
        assert_eq!(p.reading, "orthotropic");
    }
    // Right CN VI: with the left eye fixating, the right eye turns in, the
    // more the further the gaze goes to the right; in left gaze it is aligned.
    let cn6 = Arc::new(ocular_cli::load_model(None, &["cn6:right".to_owned()]).unwrap());
    let points = chart(&healthy, &cn6, &policy, &[15.0], 1.0).unwrap();
    let at = |h: f64| {
        points
            .iter()
            .find(|p| p.fixing == Side::Left && p.target_deg == [h, 0.0])
            .unwrap()
    };
    // The right eye's deviation to the left (negative azimuth) is nasal.
    assert!(at(15.0).deviation_pd[0] < -10.0, "{:?}", at(15.0));
    assert!(at(15.0).reading.starts_with("esotropia"), "{:?}", at(15.0));
    assert!(at(15.0).deviation_pd[0] < at(0.0).deviation_pd[0] - 10.0);
    assert!(at(-15.0).deviation_pd[0].abs() < 1.0, "{:?}", at(-15.0));
    // The sound eye fixates every position.
    for p in points.iter().filter(|p| p.fixing == Side::Left) {
        assert!(p.fixation_error_deg.iter().all(|e| e.abs() < 0.05), "{p:?}");
    }
    // A network policy (the paper's actor, imprecise) gives a chart too.
    let paper = ocular_rl::Policy::load("jeyerl:paper").unwrap();
    let points = chart(&healthy, &cn6, &paper, &[15.0], 1.0).unwrap();
    assert!(points.iter().all(|p| p
        .deviation_deg
        .iter()
        .chain(&p.fixation_error_deg)
        .all(|v| v.is_finite())));
    // Bad settings are errors.
    assert!(chart(&healthy, &healthy, &policy, &[50.0], 1.0).is_err());
    assert!(chart(&healthy, &healthy, &policy, &[15.0], 0.1).is_err());
}

#[test]
fn eval_writes_the_hess_chart() {
    let out = tmp("hess");
    let o = ocular()
        .args([
            "eval",
            "--protocol",
            "hess",
            "--policy",
            "controller:fixation",
        ])
        .args(["--variant", "recess:rMR:5", "--hess-fields", "15", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("primary position"), "{text}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("hess.json")).unwrap()).unwrap();
    assert_eq!(json["points"].as_array().unwrap().len(), 18);
    assert_eq!(json["variants"][0], "recess:rMR:5");
    assert!(out.join("hess.png").exists());
}

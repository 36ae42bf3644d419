//! The `ocular simulate` command end to end: good files and bad files.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use std::path::{Path, PathBuf};
use std::process::Command;

fn ocular() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ocular"))
}

const HEADER: &str = "rLR,rMR,rSR,rIR,rSO,rIO,lLR,lMR,lSR,lIR,lSO,lIO";

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ocular-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn write(path: &Path, text: &str) {
    std::fs::write(path, text).unwrap();
}

fn simulate(input: &Path, out: &Path) -> std::process::Output {
    ocular()
        .args(["simulate", "--excitations"])
        .arg(input)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn simulate_writes_one_row_per_step_plus_the_start() {
    let input = tmp("ok.csv");
    let out = tmp("ok.out.csv");
    let row = "0.05,".repeat(11) + "0.05";
    write(&input, &format!("{HEADER}\n{row}\n{row}\n{row}\n"));
    let o = simulate(&input, &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 5);
    let header: Vec<&str> = lines[0].split(',').collect();
    assert_eq!(header[0], "time");
    assert!(header.contains(&"rab_ad_duction") && header.contains(&"rab_ad_duction.speed"));
    assert!(header.contains(&"lIO.tendon_force") && header.contains(&"RPOG.z"));
    assert!(
        !header.contains(&"ball_tx"),
        "locked coordinates are not outputs"
    );
    let t: f64 = lines[4].split(',').next().unwrap().parse().unwrap();
    assert!((t - 0.03).abs() < 1e-12);
}

#[test]
fn columns_may_come_in_any_order() {
    let names: Vec<&str> = HEADER.split(',').rev().collect();
    let input = tmp("rev.csv");
    let out = tmp("rev.out.csv");
    let mut vals = ["0.05"; 12];
    vals[0] = "0.9"; // lIO in reversed order
    write(
        &input,
        &format!("{}\n{}\n", names.join(","), vals.join(",")),
    );
    assert!(simulate(&input, &out).status.success());
}

fn expect_error(name: &str, body: &str, needle: &str) {
    let input = tmp(&format!("{name}.csv"));
    let out = tmp(&format!("{name}.out.csv"));
    let _ = std::fs::remove_file(&out);
    write(&input, body);
    let o = simulate(&input, &out);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{name} should fail");
    assert!(err.contains(needle), "{name}: '{needle}' not in: {err}");
    assert!(!out.exists(), "{name}: nothing may be written");
}

#[test]
fn bad_files_are_clear_errors_with_the_line_and_write_nothing() {
    let ok = "0.05,".repeat(11) + "0.05";
    expect_error(
        "unknown",
        &format!("{},rXX\n{ok},0.1\n", HEADER),
        "unknown muscle 'rXX'",
    );
    expect_error("missing", "rLR,rMR\n0.1,0.1\n", "no column for muscle");
    expect_error(
        "count",
        &format!("{HEADER}\n{ok}\n0.1,0.2\n"),
        ":3: 2 values, expected 12",
    );
    expect_error(
        "text",
        &format!(
            "{HEADER}\n{}\n",
            "abc,".to_owned() + &"0.05,".repeat(10) + "0.05"
        ),
        ":2: 'abc'",
    );
    expect_error(
        "nan",
        &format!(
            "{HEADER}\n{ok}\n{}\n",
            "NaN,".to_owned() + &"0.05,".repeat(10) + "0.05"
        ),
        ":3: rLR is NaN",
    );
    expect_error(
        "range",
        &format!(
            "{HEADER}\n{}\n",
            "1.5,".to_owned() + &"0.05,".repeat(10) + "0.05"
        ),
        ":2: rLR = 1.5 is outside [0, 1]",
    );
    expect_error("empty", &format!("{HEADER}\n"), "no excitation rows");
}

#[test]
fn help_lists_the_commands() {
    let o = ocular().arg("--help").output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    for c in ["simulate", "validate", "bench"] {
        assert!(text.contains(c), "{c} missing from --help");
    }
}

#[test]
fn render_writes_a_gif_and_a_png_and_rejects_bad_policies() {
    let gif = tmp("ep.gif");
    let o = ocular()
        .args([
            "render",
            "--policy",
            "jeyerl:paper",
            "--steps",
            "5",
            "--target",
            "0.05,-0.05",
            "--out",
        ])
        .arg(&gif)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("5 frames"));
    let png = tmp("ep.png");
    let input = tmp("render.csv");
    let row = "0.3,".repeat(11) + "0.3";
    write(&input, &format!("{HEADER}\n{row}\n{row}\n"));
    let o = ocular()
        .args(["render", "--excitations"])
        .arg(&input)
        .arg("--out")
        .arg(&png)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
    let o = ocular()
        .args(["render", "--policy", "torch:model.pt", "--out"])
        .arg(&gif)
        .output()
        .unwrap();
    assert!(!o.status.success());
}

#[test]
fn equilibrate_starts_elastic_fibres_at_opensims_equilibrium() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../ocular-sim/tests/golden/compliant/damped");
    let input = tmp("eq.csv");
    let row = "0.05,".repeat(11) + "0.05";
    write(&input, &format!("{HEADER}\n{row}\n"));
    let col = |text: &str, name: &str| -> f64 {
        let lines: Vec<&str> = text.lines().collect();
        let i = lines[0].split(',').position(|h| h == name).unwrap();
        lines[1].split(',').nth(i).unwrap().parse().unwrap()
    };
    let mut runs = Vec::new();
    for eq in [false, true] {
        let out = tmp(&format!("eq{eq}.out.csv"));
        let mut cmd = ocular();
        cmd.args(["simulate", "--excitations"])
            .arg(&input)
            .arg("--model")
            .arg(dir.join("model.osim"))
            .arg("--out")
            .arg(&out);
        if eq {
            cmd.arg("--equilibrate");
        }
        let o = cmd.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        runs.push(std::fs::read_to_string(&out).unwrap());
    }
    // Without: initializeState's default_fiber_length; with: OpenSim's
    // equilibrateMuscles (equilibrium.csv, case "default", rLR).
    assert_eq!(col(&runs[0], "rLR.fiber_length"), 0.1);
    let opensim = 0.04287816028039443;
    assert!((col(&runs[1], "rLR.fiber_length") - opensim).abs() < 1e-9);
}

/// `--sample-ms 1`: ten rows per step at 1 ms spacing, the rows at the
/// control steps within the integrator's accuracy of the 10 ms run;
/// `--sample-ms 3` is refused.
#[test]
fn sample_ms_writes_rows_between_the_steps() {
    let input = tmp("sampled.csv");
    let (coarse, fine) = (tmp("coarse.out.csv"), tmp("fine.out.csv"));
    let rows: Vec<String> = (0..6)
        .map(|k| {
            (0..12)
                .map(|i| format!("{:.2}", ((i * 5 + k * 3) % 10) as f64 / 10.0))
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect();
    write(&input, &format!("{HEADER}\n{}\n", rows.join("\n")));
    assert!(simulate(&input, &coarse).status.success());
    let o = ocular()
        .args(["simulate", "--sample-ms", "1", "--excitations"])
        .arg(&input)
        .arg("--out")
        .arg(&fine)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = |p: &Path| -> Vec<Vec<f64>> {
        std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect()
    };
    let (c, f) = (read(&coarse), read(&fine));
    assert_eq!(c.len(), 7);
    assert_eq!(f.len(), 61);
    for (i, r) in f.iter().enumerate() {
        assert!((r[0] - i as f64 * 1e-3).abs() < 1e-12);
    }
    // Angles (columns 1..=6, rad) at the control steps: within 1e-4 rad.
    for k in 0..7 {
        for j in 1..=6 {
            let d = (c[k][j] - f[10 * k][j]).abs();
            assert!(d < 1e-4, "step {k}, column {j}: {d}");
        }
    }
    let o = ocular()
        .args(["simulate", "--sample-ms", "3", "--excitations"])
        .arg(&input)
        .arg("--out")
        .arg(tmp("bad.out.csv"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("must divide"));
}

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

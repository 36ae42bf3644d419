//! `ocular train`, `eval`, `reproduce` and `render --policy` end to end.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use std::path::{Path, PathBuf};
use std::process::Command;

fn ocular() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ocular"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ocular-agent-cli-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    d
}

fn ok(o: &std::process::Output) {
    assert!(
        o.status.success(),
        "failed: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A PNG with the right signature, some size and more than one colour.
fn assert_figure(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|_| panic!("{} missing", path.display()));
    assert!(bytes.starts_with(b"\x89PNG"), "{}", path.display());
    let decoder = png::Decoder::new(std::io::Cursor::new(&bytes));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert!(
        info.width >= 400 && info.height >= 300,
        "{}",
        path.display()
    );
    let px = &buf[..info.buffer_size()];
    let first = &px[..3];
    let differing = px.chunks(3).filter(|p| p != &first).count();
    assert!(
        differing > px.len() / 3 / 100,
        "{} is nearly blank",
        path.display()
    );
}

#[test]
fn eval_grid_writes_the_table_and_every_figure() {
    let out = tmp("eval");
    let o = ocular()
        .args([
            "eval",
            "--policy",
            "jeyerl:paper",
            "--episodes-per-cell",
            "2",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    ok(&o);
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table.json")).unwrap()).unwrap();
    assert_eq!(j["cells"].as_array().unwrap().len(), 9);
    assert_eq!(j["overall"]["episodes"], 18);
    assert!(j["overall"]["r_mean_cm"].as_f64().unwrap() > 0.0);
    for f in [
        "grid_distance.png",
        "grid_activations_right.png",
        "grid_activations_left.png",
        "activations_episode.png",
    ] {
        assert_figure(&out.join(f));
    }
    assert!(std::fs::read_to_string(out.join("table.md"))
        .unwrap()
        .contains("**all**"));
    let o = ocular()
        .args([
            "eval",
            "--policy",
            "jeyerl:paper",
            "--protocol",
            "random",
            "--episodes",
            "3",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    ok(&o);
    assert_figure(&out.join("step_reward.png"));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("returns.json")).unwrap()).unwrap();
    assert_eq!(r["returns"].as_array().unwrap().len(), 3);
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn reproduce_trains_evaluates_and_reports() {
    let out = tmp("reproduce");
    std::fs::create_dir_all(&out).unwrap();
    // A tiny SAC that updates from its 60th step and records a curve.
    let cfg = out.join("sac.toml");
    std::fs::write(
        &cfg,
        "agent = \"sac\"\neval_every = 1\n[task]\nobservation = \"egocentric\"\nreward = \"precision\"\n[sac]\nhidden = [32]\nbatch_size = 32\nrandom_steps = 60\n",
    )
    .unwrap();
    let o = ocular()
        .args([
            "reproduce",
            "--episodes",
            "2",
            "--episodes-per-cell",
            "1",
            "--quiet",
            "--config",
        ])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    ok(&o);
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("Table 2"));
    assert!(report.contains("**overall**"), "side-by-side table");
    assert!(report.contains("| **all** |"), "our table in full");
    for f in [
        "phase1/milestone_reward.png",
        "phase1/last_milestones_step_reward.png",
        "phase1/activations_last_milestone.png",
        "phase2/grid_distance.png",
        "phase2/grid_activations_right.png",
        "phase2/grid_activations_left.png",
        "paper_actor/grid_distance.png",
        "learning_curve.png",
    ] {
        assert_figure(&out.join(f));
    }
    assert!(report.contains("SAC on the precision reward"), "{report}");
    let curve = std::fs::read_to_string(out.join("train/curve.jsonl")).unwrap();
    assert_eq!(curve.lines().count(), 2, "one point per episode");
    assert!(out.join("phase2/table.json").exists());
    assert!(out.join("train/milestones/000.safetensors").exists());

    // The trained policy renders, and trains on with --resume.
    let gif = out.join("episode.gif");
    let o = ocular()
        .args(["render", "--steps", "5", "--policy"])
        .arg(out.join("train"))
        .arg("--out")
        .arg(&gif)
        .output()
        .unwrap();
    ok(&o);
    assert!(std::fs::read(&gif).unwrap().starts_with(b"GIF89a"));
    let o = ocular()
        .args(["train", "--resume", "--episodes", "3", "--quiet", "--out"])
        .arg(out.join("train"))
        .output()
        .unwrap();
    ok(&o);
    let log = std::fs::read_to_string(out.join("train/log.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 3);
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn bad_policies_and_configs_are_clear_errors() {
    let out = tmp("bad");
    let o = ocular()
        .args([
            "eval",
            "--policy",
            "/nonexistent/actor.safetensors",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("nonexistent"));
    std::fs::create_dir_all(&out).unwrap();
    let cfg = out.join("bad.toml");
    std::fs::write(&cfg, "[ddpg]\ngama = 0.9\n").unwrap();
    let o = ocular()
        .args(["train", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(out.join("run"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("gama"));
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn train_feeds_the_learner_from_several_environments() {
    let out = tmp("vec");
    let cfg = out.join("small.toml");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(
        &cfg,
        "checkpoint_every = 2\n[task]\nmax_steps = 10\n[ddpg]\nbatch_size = 8\n",
    )
    .unwrap();
    let o = ocular()
        .args([
            "train",
            "--episodes",
            "4",
            "--num-envs",
            "2",
            "--paths",
            "table:9",
            "--quiet",
            "--config",
        ])
        .arg(&cfg)
        .arg("--out")
        .arg(out.join("run"))
        .output()
        .unwrap();
    ok(&o);
    let config = std::fs::read_to_string(out.join("run/config.toml")).unwrap();
    assert!(
        config.contains("num_envs = 2") && config.contains("paths = \"table:9\""),
        "{config}"
    );
    let log = std::fs::read_to_string(out.join("run/log.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 4);
    // A checkpoint cadence that splits rounds is refused.
    let o = ocular()
        .args([
            "train",
            "--episodes",
            "3",
            "--num-envs",
            "3",
            "--quiet",
            "--config",
        ])
        .arg(&cfg)
        .arg("--out")
        .arg(out.join("odd"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("multiple of num_envs"));
    std::fs::remove_dir_all(&out).ok();
}

/// `bench --json` is one JSON object with the documented keys, the learner's
/// phases among them.
#[test]
fn bench_json_has_the_documented_keys() {
    let o = ocular()
        .args(["bench", "--steps", "20", "--agent", "2", "--json"])
        .output()
        .unwrap();
    ok(&o);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in [
        "plant_steps_per_s",
        "env_steps_per_s",
        "vec_env_steps_per_s",
        "evaluations_per_step",
        "stolen_share",
        "ddpg_updates_per_s",
        "train_steps_per_s",
    ] {
        assert!(v.get(key).is_some(), "{key} missing: {v}");
    }
    assert!(v["plant_steps_per_s"].as_f64().unwrap() > 0.0);
    let phases = v["update_ms"].as_object().unwrap();
    for key in [
        "forward",
        "critic_backward",
        "critic_adam",
        "actor_through_critic",
        "actor_backward",
    ] {
        assert!(phases[key].as_f64().unwrap() >= 0.0, "{key}");
    }
    // On Linux the share comes from /proc/stat and is a fraction.
    if let Some(s) = v["stolen_share"].as_f64() {
        assert!((0.0..=1.0).contains(&s), "{s}");
    }
}

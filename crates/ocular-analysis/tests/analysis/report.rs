//! `analyze_to_dir`: the files, their contents, and nothing half written.

use std::path::Path;

use glam::DVec3;
use ocular_analysis::{
    analyze_csv_to_dir, analyze_to_dir, AnalysisError, AnalysisOptions, SaccadeParams,
};
use serde_json::Value;

use crate::synth::{axis_angle, main_sequence_duration_s, min_jerk, xyz_angles, Scratch, Synth};

/// Both eyes pursuing a target that moves horizontally, with two
/// binocular saccades on top; joint angles obeying Listing's law.
fn full() -> Synth {
    let dt = 1e-3;
    let n = 900;
    let mut s = Synth::fixation(n, dt);
    let time = s.time.clone();
    let sacc = [(0.2, 10.0, DVec3::Y), (0.5, 6.0, DVec3::Z)];
    let w = 2.0 * std::f64::consts::PI * 0.8;
    let smooth = |t: f64| 4.0 * (w * t).sin();
    for right in [true, false] {
        let e = s.eye_mut(right);
        let mut angles = Vec::new();
        for (i, &t) in time.iter().enumerate() {
            // Rotation vectors in the y–z plane: Listing's law holds exactly.
            let mut r = DVec3::Y * smooth(t);
            for (t0, a, axis) in sacc {
                r += axis * a * min_jerk((t - t0) / main_sequence_duration_s(a));
            }
            let m = axis_angle(r.normalize_or(DVec3::Y), r.length().to_radians());
            angles.push(xyz_angles(m));
            e.gaze[i] = m * DVec3::X;
        }
        e.angles = Some(angles);
    }
    s.target = Some(
        time.iter()
            .map(|&t| {
                let g = axis_angle(DVec3::Y, smooth(t).to_radians()) * DVec3::X;
                (DVec3::new(0.08, 0.05, 0.0) + g).to_array()
            })
            .collect(),
    );
    s
}

fn read_json(p: &Path) -> Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn is_png(p: &Path) -> bool {
    std::fs::read(p).is_ok_and(|b| b.len() > 1000 && b.starts_with(b"\x89PNG\r\n\x1a\n"))
}

#[test]
fn writes_every_file_with_valid_contents() {
    let dir = Scratch::new("full");
    let out = dir.0.join("out");
    let summary =
        analyze_to_dir(&full().trajectory(), &out, &AnalysisOptions::default()).expect("analysis");
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .expect("out exists")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "hering.json",
            "listing.json",
            "listing.png",
            "main_sequence.png",
            "pursuit.json",
            "pursuit.png",
            "saccades.json",
            "summary.json",
            "vergence.json"
        ]
    );
    // No temporary directory left beside it.
    assert_eq!(dir.list(), ["out"]);

    let sacc = read_json(&out.join("saccades.json"));
    let list = sacc.as_array().expect("a list");
    assert_eq!(list.len(), 4, "{sacc}");
    for s in list {
        let obj = s.as_object().expect("an object");
        let mut keys: Vec<&str> = obj.keys().map(String::as_str).collect();
        keys.sort();
        assert_eq!(
            keys,
            [
                "amplitude_deg",
                "duration_ms",
                "eye",
                "onset_s",
                "peak_velocity_deg_s"
            ]
        );
        assert!(matches!(obj["eye"].as_str(), Some("right" | "left")));
        // Amplitudes include the pursuit during the saccade; durations end
        // where the speed levels off onto the pursuit.
        let a = obj["amplitude_deg"].as_f64().expect("number");
        let want = if (a - 10.0).abs() < 1.0 { 10.0 } else { 6.0 };
        assert!((a - want).abs() < 1.0, "{s}");
        let d = obj["duration_ms"].as_f64().expect("number");
        assert!(
            (d / (main_sequence_duration_s(want) * 1e3) - 1.0).abs() < 0.1,
            "{s}"
        );
    }
    let listing = read_json(&out.join("listing.json"));
    for eye in ["right", "left"] {
        let p = &listing[eye];
        assert!(
            p["thickness_deg"].as_f64().expect("number") < 0.01,
            "{listing}"
        );
        assert_eq!(p["normal"].as_array().map(Vec::len), Some(3));
        assert!(p["offset_deg"].is_f64() && p["samples"].as_u64() == Some(900));
    }
    let hering = read_json(&out.join("hering.json"));
    let pairs = hering.as_array().expect("a list");
    assert_eq!(pairs.len(), 2);
    for p in pairs {
        for k in [
            "onset_s",
            "amplitude_ratio",
            "peak_velocity_ratio",
            "right_amplitude_deg",
            "left_amplitude_deg",
        ] {
            assert!(p[k].is_f64(), "{k}: {p}");
        }
        assert!((p["amplitude_ratio"].as_f64().expect("number") - 1.0).abs() < 1e-6);
    }
    let pursuit = read_json(&out.join("pursuit.json"));
    assert_eq!(pursuit.as_array().map(Vec::len), Some(2), "{pursuit}");
    assert!(pursuit[0]["gain"].is_f64() && pursuit[0]["lag_ms"].is_f64());
    let v = read_json(&out.join("vergence.json"));
    assert!(
        v["final_deg"].is_f64() && v["mean_abs_error_deg"].is_f64(),
        "{v}"
    );
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["right"]["saccades"].as_u64(), Some(2), "{s}");
    assert_eq!(s["left"]["saccades"].as_u64(), Some(2), "{s}");
    assert_eq!(s["hering_pairs"].as_u64(), Some(2));
    assert!(
        (s["sample_interval_ms"].as_f64().expect("number") - 1.0).abs() < 1e-9,
        "{s}"
    );
    assert_eq!(serde_json::to_value(&summary).expect("serialisable"), s);
    for png in ["main_sequence.png", "listing.png", "pursuit.png"] {
        assert!(is_png(&out.join(png)), "{png}");
    }
}

#[test]
fn optional_outputs_follow_the_inputs_and_stale_ones_go() {
    let dir = Scratch::new("optional");
    let out = dir.0.join("out");
    analyze_to_dir(&full().trajectory(), &out, &AnalysisOptions::default()).expect("analysis");
    std::fs::write(out.join("notes.txt"), "mine").expect("writing a user file");
    // Again into the same directory, without angles and target.
    let mut s = full();
    s.right.angles = None;
    s.left.angles = None;
    s.target = None;
    let summary =
        analyze_to_dir(&s.trajectory(), &out, &AnalysisOptions::default()).expect("analysis");
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .expect("out exists")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "hering.json",
            "main_sequence.png",
            "notes.txt",
            "saccades.json",
            "summary.json",
            "vergence.json"
        ]
    );
    assert!(summary.right.listing_thickness_deg.is_none() && summary.right.pursuit_gain.is_none());
    assert_eq!(dir.list(), ["out"]);
}

#[test]
fn nothing_is_written_on_error() {
    let dir = Scratch::new("errors");
    // An output path that is a file.
    let file = dir.0.join("taken");
    std::fs::write(&file, "x").expect("writing");
    let e = analyze_to_dir(&full().trajectory(), &file, &AnalysisOptions::default())
        .expect_err("not a directory");
    assert!(matches!(e, AnalysisError::NotADirectory { .. }), "{e:?}");
    assert_eq!(dir.list(), ["taken"]);

    // Invalid options.
    let bad = AnalysisOptions {
        saccade: SaccadeParams {
            floor_deg_s: 50.0,
            ..SaccadeParams::default()
        },
        ..AnalysisOptions::default()
    };
    let out = dir.0.join("out");
    let e = analyze_to_dir(&full().trajectory(), &out, &bad).expect_err("floor above detection");
    assert!(
        matches!(
            e,
            AnalysisError::InvalidParameter {
                name: "floor_deg_s",
                ..
            }
        ),
        "{e:?}"
    );
    assert_eq!(dir.list(), ["taken"]);

    // An invalid CSV.
    let csv = dir.0.join("bad.csv");
    let text = full().csv().replacen("\n", "\nnan,", 1);
    std::fs::write(&csv, text).expect("writing");
    let e = analyze_csv_to_dir(&csv, &out, &AnalysisOptions::default()).expect_err("bad CSV");
    assert!(e.to_string().contains("line 2"), "{e}");
    assert_eq!(dir.list(), ["bad.csv", "taken"]);

    // A valid CSV then works.
    std::fs::write(&csv, full().csv()).expect("writing");
    analyze_csv_to_dir(&csv, &out, &AnalysisOptions::default()).expect("analysis");
    assert_eq!(dir.list(), ["bad.csv", "out", "taken"]);
}

/// Several episodes: each one's saccades (none at the jump from one
/// episode's last gaze to the next one's first), onsets laid end to end,
/// Listing's plane through all of them, pursuit per episode, vergence over
/// all samples.
#[test]
fn episodes_are_analysed_each_and_pooled() {
    let (one, many) = (Scratch::new("one"), Scratch::new("many"));
    let traj = full().trajectory();
    let opts = AnalysisOptions::default();
    let a = analyze_to_dir(&traj, &one.0, &opts).unwrap();
    let b = ocular_analysis::analyze_episodes_to_dir(
        &[traj.clone(), traj.clone(), traj.clone()],
        &many.0,
        &opts,
    )
    .unwrap();
    assert_eq!(b.right.saccades, 3 * a.right.saccades);
    assert_eq!(b.left.saccades, 3 * a.left.saccades);
    assert_eq!(b.hering_pairs, 3 * a.hering_pairs);
    assert_eq!(b.samples, 3 * a.samples);
    let (sa, sb) = (
        read_json(&one.0.join("saccades.json")),
        read_json(&many.0.join("saccades.json")),
    );
    let onsets = |v: &Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|s| s["onset_s"].as_f64().unwrap())
            .collect()
    };
    let (oa, ob) = (onsets(&sa), onsets(&sb));
    let period = a.duration_s + 1e-3;
    for (k, o) in oa.iter().enumerate() {
        for e in 0..3 {
            let want = o + e as f64 * period;
            assert!(
                ob.iter().any(|x| (x - want).abs() < 1e-9),
                "saccade {k} of episode {e} at {want} s: {ob:?}"
            );
        }
    }
    let thick = |s: &ocular_analysis::Summary| s.right.listing_thickness_deg.unwrap();
    assert!(
        (thick(&b) - thick(&a)).abs() < 1e-6,
        "{} vs {}",
        thick(&b),
        thick(&a)
    );
    assert_eq!(
        read_json(&many.0.join("pursuit.json"))
            .as_array()
            .unwrap()
            .len(),
        3 * read_json(&one.0.join("pursuit.json"))
            .as_array()
            .unwrap()
            .len()
    );
    let gain = |s: &ocular_analysis::Summary| s.right.pursuit_gain.unwrap();
    assert!((gain(&a) - gain(&b)).abs() < 1e-9);
    assert_eq!(
        read_json(&many.0.join("vergence.json"))["samples"]
            .as_u64()
            .unwrap(),
        3 * read_json(&one.0.join("vergence.json"))["samples"]
            .as_u64()
            .unwrap()
    );
    assert!(ocular_analysis::analyze_episodes_to_dir(&[], &many.0, &opts).is_err());
}

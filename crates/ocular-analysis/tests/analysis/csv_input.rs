//! Reading trajectory CSVs: columns, order, errors.

use glam::DVec3;
use ocular_analysis::{listing_plane, AnalysisError, Eye, Location, Trajectory};

use crate::synth::{axis_angle, xyz_angles, Synth};

fn sample() -> Synth {
    let mut s = Synth::fixation(6, 1e-3);
    for (i, g) in s.right.gaze.iter_mut().enumerate() {
        *g = axis_angle(DVec3::Y, 0.01 * i as f64) * DVec3::X;
    }
    s
}

/// Replaces field `col` (by header name) of data row `row` (0-based).
fn set_field(csv: &str, row: usize, col: &str, value: &str) -> String {
    let mut lines: Vec<String> = csv.lines().map(str::to_owned).collect();
    let k = lines[0]
        .split(',')
        .position(|h| h == col)
        .expect("column present");
    let mut f: Vec<String> = lines[row + 1].split(',').map(str::to_owned).collect();
    f[k] = value.to_owned();
    lines[row + 1] = f.join(",");
    lines.join("\n") + "\n"
}

/// Drops the column `col`.
fn drop_column(csv: &str, col: &str) -> String {
    let k = csv
        .lines()
        .next()
        .and_then(|h| h.split(',').position(|x| x == col))
        .expect("column present");
    csv.lines()
        .map(|l| {
            let mut f: Vec<&str> = l.split(',').collect();
            f.remove(k);
            f.join(",")
        })
        .collect::<Vec<_>>()
        .join("\n")
        + "\n"
}

fn read(csv: &str) -> Result<Trajectory, AnalysisError> {
    Trajectory::from_csv_reader(csv.as_bytes())
}

#[test]
fn reads_shuffled_columns_and_ignores_extras() {
    let s = sample();
    let csv = s.csv();
    assert!(
        !csv.starts_with("time,"),
        "the fixture shuffles the columns"
    );
    let a = read(&csv).expect("valid CSV");
    let b = s.trajectory();
    assert_eq!(a.len(), 6);
    assert_eq!(a.time_s(), b.time_s());
    for eye in Eye::BOTH {
        for (x, y) in a.gaze(eye).iter().zip(b.gaze(eye)) {
            assert!((*x - *y).length() < 1e-13);
        }
        assert!(a.angles_rad(eye).is_none());
    }
    assert!(a.target_m().is_none());
    // The right eye turns by 0.01 rad per ms: 573 °/s.
    let v = a.angular_speed_deg_s(Eye::Right)[2];
    assert!((v - 0.01f64.to_degrees() * 1e3).abs() < 1e-6, "{v}");
    // A NaN in a column the analysis does not use is fine.
    read(&set_field(&csv, 2, "rLR.activation", "NaN")).expect("extra columns are ignored");
}

#[test]
fn reads_angles_and_target_when_present() {
    let mut s = sample();
    let angles: Vec<[f64; 3]> = (0..6)
        .map(|i| xyz_angles(axis_angle(DVec3::Z, 0.02 * i as f64)))
        .collect();
    s.right.angles = Some(angles.clone());
    s.left.angles = Some(angles);
    s.target = Some(vec![[1.0, 0.05, 0.0]; 6]);
    let t = read(&s.csv()).expect("valid CSV");
    assert_eq!(t.angles_rad(Eye::Left).map(<[_]>::len), Some(6));
    assert_eq!(t.target_m().map(<[_]>::len), Some(6));
    assert!(listing_plane(&t, Eye::Right).is_some());
}

#[test]
fn missing_column_is_named() {
    let csv = drop_column(&sample().csv(), "LPOG.y");
    let e = read(&csv).expect_err("LPOG.y is required");
    assert!(
        matches!(&e, AnalysisError::MissingColumn { column } if column == "LPOG.y"),
        "{e:?}"
    );
    assert!(e.to_string().contains("LPOG.y"), "{e}");
    let e = read(&drop_column(&sample().csv(), "time")).expect_err("time is required");
    assert!(e.to_string().contains("`time`"), "{e}");
}

#[test]
fn partial_optional_groups_are_errors() {
    let mut s = sample();
    s.target = Some(vec![[1.0, 0.0, 0.0]; 6]);
    let e = read(&drop_column(&s.csv(), "target.z")).expect_err("target.z missing");
    assert!(
        matches!(&e, AnalysisError::MissingColumn { column } if column == "target.z"),
        "{e:?}"
    );
}

#[test]
fn non_finite_value_names_line_and_column() {
    // Data row 3 is file line 5 (the header is line 1).
    let csv = set_field(&sample().csv(), 3, "REye.z", "NaN");
    let e = read(&csv).expect_err("NaN");
    match &e {
        AnalysisError::NonFinite {
            location, column, ..
        } => {
            assert_eq!(*location, Location::Line(5));
            assert_eq!(column, "REye.z");
        }
        other => panic!("{other:?}"),
    }
    let msg = e.to_string();
    assert!(msg.contains("line 5") && msg.contains("REye.z"), "{msg}");

    let e = read(&set_field(&sample().csv(), 0, "time", "inf")).expect_err("inf");
    assert!(
        matches!(
            e,
            AnalysisError::NonFinite {
                location: Location::Line(2),
                ..
            }
        ),
        "{e:?}"
    );
}

#[test]
fn unparsable_value_names_line_and_column() {
    let csv = set_field(&sample().csv(), 1, "LEye.x", "abc");
    let e = read(&csv).expect_err("not a number");
    assert!(
        matches!(&e, AnalysisError::Unparsable { location: Location::Line(3), column, value }
            if column == "LEye.x" && value == "abc"),
        "{e:?}"
    );
    let e = read(&set_field(&sample().csv(), 2, "RPOG.y", "")).expect_err("empty field");
    assert!(
        e.to_string().contains("line 4") && e.to_string().contains("RPOG.y"),
        "{e}"
    );
}

#[test]
fn time_must_increase() {
    let s = sample();
    let t2 = format!("{:.15e}", s.time[2]);
    let e = read(&set_field(&s.csv(), 3, "time", &t2)).expect_err("repeated time");
    assert!(
        matches!(
            e,
            AnalysisError::TimeNotIncreasing {
                location: Location::Line(5),
                ..
            }
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains("strictly increase"), "{e}");
}

#[test]
fn too_few_rows() {
    let csv = sample().csv();
    let short: String = csv.lines().take(3).map(|l| format!("{l}\n")).collect();
    let e = read(&short).expect_err("two rows");
    assert!(matches!(e, AnalysisError::TooFewRows { rows: 2 }), "{e:?}");
}

#[test]
fn ragged_row_is_a_csv_error() {
    let mut csv = sample().csv();
    csv.push_str("1,2,3\n");
    let e = read(&csv).expect_err("short row");
    assert!(
        matches!(e, AnalysisError::Csv { line: Some(8), .. }),
        "{e:?}"
    );
}

#[test]
fn missing_file_names_the_path() {
    let e = Trajectory::from_csv_path("/nonexistent/traj.csv").expect_err("no such file");
    assert!(e.to_string().contains("/nonexistent/traj.csv"), "{e}");
}

#[test]
fn in_memory_errors_name_the_sample() {
    let s = sample();
    let r = s.right.clone();
    let e = Trajectory::new(
        s.time.clone(),
        ocular_analysis::EyeSamples {
            centre_m: r.centre.clone(),
            pog_m: r
                .centre
                .iter()
                .zip(&r.gaze)
                .map(|(c, g)| (DVec3::from_array(*c) + *g).to_array())
                .collect(),
            angles_rad: None,
        },
        ocular_analysis::EyeSamples {
            centre_m: s.left.centre.clone(),
            pog_m: s.left.centre.clone(),
            angles_rad: None,
        },
        None,
    )
    .expect_err("gaze undefined");
    assert!(
        matches!(
            e,
            AnalysisError::DegenerateGaze {
                eye: Eye::Left,
                location: Location::Sample(0)
            }
        ),
        "{e:?}"
    );
    let e = Trajectory::new(
        vec![0.0, 1.0, 2.0],
        Default::default(),
        Default::default(),
        None,
    )
    .expect_err("no samples");
    assert!(
        matches!(
            e,
            AnalysisError::LengthMismatch {
                found: 0,
                expected: 3,
                ..
            }
        ),
        "{e:?}"
    );
}

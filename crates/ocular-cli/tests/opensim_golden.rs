//! ocular against OpenSim 4.6 on every committed reference sequence
//! (crates/ocular-sim/tests/golden, made by tools/opensim_golden.py).

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use std::path::PathBuf;

use ocular_cli::validate::{compare, golden_model_path, golden_pairs, Agreement, Measures};
use ocular_cli::PlantSetup;
use ocular_model::{default_model, load_osim};
use ocular_sim::{Integrator, Paths};

/// Both ways of computing paths: exact geometry and the default table.
fn setups() -> [PlantSetup; 2] {
    [
        PlantSetup::exact(Integrator::default()),
        PlantSetup {
            integrator: Integrator::default(),
            paths: Paths::TABLE,
        },
    ]
}

/// The limits on whole sequences: gaze 0.05° RMS and 0.2° max, tendon force
/// 1 % F_max, and the gaze limit for the whole orientation (gaze does not
/// see torsion).
fn assert_within_limits(g: &Agreement, what: &str) {
    assert_measures(&g.whole(), [0.05, 0.2, 0.01], what);
}

/// Half the limits (the margin that keeps unseen sequences inside them),
/// held up to a sequence's first pole passage: beyond it the reference
/// itself is uncertain by a good part of the margin
/// (`ocular_cli::validate::POLE_DEG`).
fn assert_within_margins(g: &Agreement, what: &str) {
    assert_measures(
        &g.before_pole,
        [0.025, 0.1, 0.005],
        &format!("{what} before the pole"),
    );
}

fn assert_measures(m: &Measures, [rms, max, tendon]: [f64; 3], what: &str) {
    assert!(
        m.gaze_rms_deg <= rms,
        "{what}: gaze RMS {:.4}°",
        m.gaze_rms_deg
    );
    assert!(
        m.gaze_max_deg <= max,
        "{what}: gaze max {:.4}°",
        m.gaze_max_deg
    );
    assert!(
        m.tendon_max_frac <= tendon,
        "{what}: tendon force error {:.3} % Fmax",
        100.0 * m.tendon_max_frac
    );
    assert!(
        m.orientation_max_deg <= max,
        "{what}: orientation error {:.4}°",
        m.orientation_max_deg
    );
}

fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../ocular-sim/tests/golden")
}

/// The committed suite and the generated family
/// (`tools/opensim_golden.py --family`).
fn reference_pairs() -> Vec<(PathBuf, PathBuf)> {
    let suite = golden_pairs(&golden_dir()).unwrap();
    assert!(suite.len() >= 22, "golden files missing: {}", suite.len());
    let family = golden_pairs(&golden_dir().join("family")).unwrap();
    assert!(family.len() >= 48, "family files missing: {}", family.len());
    suite.into_iter().chain(family).collect()
}

/// Every rigid-model sequence under `setup` within the limits, and within
/// the margins before any pole passage.
fn assert_suite_within_limits(model: &ocular_model::Model, setup: &PlantSetup) {
    for (exc, reference) in &reference_pairs() {
        let g = compare(model, setup, exc, reference).unwrap();
        let what = format!("{} ({})", g.name, setup.describe());
        assert_within_limits(&g, &what);
        assert_within_margins(&g, &what);
    }
}

/// The committed suite alone within the limits (settings that are not
/// offered as within them on the family).
fn assert_committed_suite_within_limits(model: &ocular_model::Model, setup: &PlantSetup) {
    for (exc, reference) in &golden_pairs(&golden_dir()).unwrap() {
        let g = compare(model, setup, exc, reference).unwrap();
        assert_within_limits(&g, &format!("{} ({})", g.name, setup.describe()));
    }
}

#[test]
fn every_sequence_matches_opensim_within_the_required_accuracy() {
    let model = default_model().unwrap();
    for setup in setups() {
        assert_suite_within_limits(&model, &setup);
    }
}

#[test]
fn the_default_meets_the_limits_at_neighbouring_tolerances_too() {
    // Errors after a pole passage are an erratic function of the tolerance
    // (each one changes the step sequence that decides the passage): a
    // default must not sit in a pocket where the family happens to pass.
    let model = default_model().unwrap();
    let Integrator::Tsit5 { tolerance } = Integrator::default() else {
        panic!("the default is Tsit5");
    };
    for factor in [0.6, 0.8, 0.9, 1.1, 1.25] {
        for paths in [Paths::Exact, Paths::TABLE] {
            let setup = PlantSetup {
                integrator: Integrator::adaptive(factor * tolerance),
                paths,
            };
            assert_suite_within_limits(&model, &setup);
        }
    }
}

#[test]
fn fixed_rk4_with_four_substeps_matches_opensim_too() {
    // Fixed steps with the hand-over to the default integrator near the
    // singularity and for a tumbling eye: the fastest setting that holds the
    // limits and margins on the family, exact and tabulated.
    let model = default_model().unwrap();
    let integrator = Integrator::Rk4 { substeps: 4 };
    assert_suite_within_limits(&model, &PlantSetup::exact(integrator));
    assert_suite_within_limits(
        &model,
        &PlantSetup {
            integrator,
            paths: Paths::TABLE,
        },
    );
}

#[test]
fn speed_paced_rk4_matches_the_committed_suite() {
    // Two substeps while the eyes are slow, three while faster, the default
    // integrator beyond. It holds the limits on the committed suite but not
    // on the family (0.45° gaze max after pole passages, 0.15° before), so
    // it is not offered as within them; this keeps it from getting worse.
    let model = default_model().unwrap();
    let integrator = Integrator::Rk4Paced { fewest: 2, most: 3 };
    assert_committed_suite_within_limits(&model, &PlantSetup::exact(integrator));
    assert_committed_suite_within_limits(
        &model,
        &PlantSetup {
            integrator,
            paths: Paths::TABLE,
        },
    );
}

#[test]
fn opensim_agreement_converges_with_tighter_tolerance() {
    // The remaining difference is integration error, not modelling error.
    let model = default_model().unwrap();
    let dir = golden_dir();
    let e = dir.join("single_rLR.excitations.csv");
    let r = dir.join("single_rLR.opensim.csv");
    let loose = compare(
        &model,
        &PlantSetup::exact(Integrator::Dp5 { tolerance: 1e-4 }),
        &e,
        &r,
    )
    .unwrap();
    let tight = compare(
        &model,
        &PlantSetup::exact(Integrator::Rk4 { substeps: 32 }),
        &e,
        &r,
    )
    .unwrap();
    assert!(tight.gaze_max_deg < 0.001, "{}", tight.gaze_max_deg);
    assert!(tight.gaze_max_deg < loose.gaze_max_deg);
    assert!(tight.tendon_max_frac < 1e-4);
}

#[test]
fn elastic_tendon_variants_match_opensim_within_the_required_accuracy() {
    // The paper's model with elastic tendons, damped and classic Hill
    // (tools/opensim_golden.py --compliant-suite): each directory holds the
    // model file OpenSim ran.
    for kind in ["damped", "undamped"] {
        let dir = golden_dir().join("compliant").join(kind);
        let path = golden_model_path(&dir).expect("model.osim");
        let model = load_osim(&path).unwrap();
        assert!(model.muscles.iter().all(|m| !m.ignore_tendon_compliance));
        let pairs = golden_pairs(&dir).unwrap();
        assert_eq!(pairs.len(), 3, "{kind}: golden files missing");
        // Fixed steps hand an elastic tendon's stiff fibre ODE to error
        // control: on their own substeps they missed OpenSim by 10° here.
        let fixed = [
            PlantSetup::exact(Integrator::Rk4Paced { fewest: 2, most: 3 }),
            PlantSetup::exact(Integrator::Rk4 { substeps: 4 }),
        ];
        for (setup, (exc, reference)) in setups()
            .iter()
            .chain(&fixed)
            .flat_map(|s| pairs.iter().map(move |p| (s, p)))
        {
            let g = compare(&model, setup, exc, reference).unwrap();
            assert_within_limits(&g, &format!("{kind}/{} ({})", g.name, setup.describe()));
        }
    }
}

#[test]
fn clinical_variants_match_opensim_within_the_required_accuracy() {
    // Weakness, resection, recession, nerve palsies and a palsy with its
    // surgery (tools/opensim_golden.py --variants): OpenSim ran the file
    // `ocular model --write` made; ocular applies the directory's specs.
    let root = golden_dir().join("variants");
    for name in ["weaken", "resect", "recess", "palsy", "cn6_surgery"] {
        let dir = root.join(name);
        let specs = ocular_cli::validate::golden_variants(&dir).unwrap();
        assert!(!specs.is_empty(), "{name}: variants.txt missing");
        let model = ocular_cli::load_model(None, &specs).unwrap();
        assert_ne!(model, default_model().unwrap(), "{name}");
        let pairs = golden_pairs(&dir).unwrap();
        assert_eq!(pairs.len(), 8, "{name}: golden files missing");
        for setup in setups() {
            for (exc, reference) in &pairs {
                let g = compare(&model, &setup, exc, reference).unwrap();
                let what = format!("{name}/{} ({})", g.name, setup.describe());
                assert_within_limits(&g, &what);
                assert_within_margins(&g, &what);
            }
        }
    }
}

#[test]
fn the_upat_model_matches_opensim_within_the_required_accuracy() {
    // A second OpenSim eye model (Filip, Stanev & Moustakas 2018): CustomJoint,
    // CoordinateCouplerConstraint, spherical WrapEllipsoid and
    // ExpressionBasedCoordinateForce (tools/opensim_golden.py --model-family;
    // OpenSim ran the file without its plugin controller).
    let dir = golden_dir().join("upat");
    let model = load_osim(&golden_model_path(&dir).expect("model.osim")).unwrap();
    assert_eq!(model.muscles.len(), 6);
    assert_eq!(model.joints[1].follows, Some(0));
    let pairs = golden_pairs(&dir).unwrap();
    assert!(
        pairs.len() >= 18,
        "upat golden files missing: {}",
        pairs.len()
    );
    for setup in setups() {
        for (exc, reference) in &pairs {
            let g = compare(&model, &setup, exc, reference).unwrap();
            let what = format!("upat/{} ({})", g.name, setup.describe());
            assert_within_limits(&g, &what);
            assert_within_margins(&g, &what);
        }
    }
}

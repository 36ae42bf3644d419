//! ocular against OpenSim 4.6 on every committed reference sequence
//! (crates/ocular-sim/tests/golden, made by tools/opensim_golden.py).

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use std::path::PathBuf;

use ocular_cli::validate::{compare, golden_model_path, golden_pairs, Agreement};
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

/// The limits: gaze 0.05° RMS and 0.2° max, tendon force 1 % F_max,
/// and the gaze limit for the whole orientation (gaze does not see torsion).
fn assert_within_limits(g: &Agreement, what: &str) {
    assert!(
        g.gaze_rms_deg <= 0.05,
        "{what}: gaze RMS {:.4}°",
        g.gaze_rms_deg
    );
    assert!(
        g.gaze_max_deg <= 0.2,
        "{what}: gaze max {:.4}°",
        g.gaze_max_deg
    );
    assert!(
        g.tendon_max_frac <= 0.01,
        "{what}: tendon force error {:.3} % Fmax",
        100.0 * g.tendon_max_frac
    );
    assert!(
        g.orientation_max_deg <= 0.2,
        "{what}: orientation error {:.4}°",
        g.orientation_max_deg
    );
}

fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../ocular-sim/tests/golden")
}

/// Every rigid-model sequence under `setup` within the limits.
fn assert_suite_within_limits(model: &ocular_model::Model, setup: &PlantSetup) {
    let pairs = golden_pairs(&golden_dir()).unwrap();
    assert!(pairs.len() >= 22, "golden files missing: {}", pairs.len());
    for (exc, reference) in &pairs {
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
    // Errors on the tumbling sequence are an erratic function of the
    // tolerance (each one changes the step sequence through the Euler
    // singularity): DP5 met the limits at 1e-3 but not at 1.1e-3 or 1.2e-3
    // (orientation 0.22°, 0.23°). A default must not sit in such a pocket.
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
    // Fixed steps with the hand-over to the default integrator near the singularity and for a
    // tumbling eye: the fast option of the README's trade-off table.
    let model = default_model().unwrap();
    assert_suite_within_limits(&model, &PlantSetup::exact(Integrator::Rk4 { substeps: 4 }));
}

#[test]
fn speed_paced_rk4_matches_opensim_too() {
    // Two substeps while the eyes are slow, three while faster, the default
    // integrator beyond: the fastest setting of the README's table, with
    // tabulated paths as it is benchmarked and with the exact geometry.
    let model = default_model().unwrap();
    let integrator = Integrator::Rk4Paced { fewest: 2, most: 3 };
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

//! Import of the paper's model in both OpenSim formats, and import errors.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use ocular_model::{default_model, parse_osim, BodyMotion, ModelError, PointLocation};

const V4: &str = include_str!("../../../models/EyeSkullModel_1_v4.osim");

#[test]
fn default_model_has_two_eyes_and_twelve_muscles() {
    let m = default_model().unwrap();
    assert_eq!(m.joints.len(), 2);
    assert_eq!(m.muscles.len(), 12);
    let names: Vec<&str> = m.muscles.iter().map(|x| x.name.as_str()).collect();
    assert_eq!(
        names,
        ["rLR", "rMR", "rSR", "rIR", "rSO", "rIO", "lLR", "lMR", "lSR", "lIR", "lSO", "lIO"]
    );
    assert_eq!(m.limit_forces.len(), 6);
    assert_eq!(m.markers.len(), 5);
    assert_eq!(m.wrap_spheres.len(), 2);
    let ball = m.body_index("ball").unwrap();
    match &m.bodies[ball].motion {
        BodyMotion::Fixed(x) => {
            assert!((x.translation - glam::DVec3::new(1.08, 1.05, 0.0)).length() < 1e-12)
        }
        other => panic!("ball should be fixed, got {other:?}"),
    }
}

#[test]
fn limit_force_units_are_converted_from_degrees() {
    let m = default_model().unwrap();
    let f = &m.limit_forces[0];
    assert!((f.upper_stiffness - 5.8836e-5 * 180.0 / std::f64::consts::PI).abs() < 1e-12);
    assert!((f.damping - 1e-6 * 180.0 / std::f64::consts::PI).abs() < 1e-15);
    assert!((f.transition - 0.01_f64.to_radians()).abs() < 1e-15);
}

#[test]
fn opensim4_format_gives_the_same_model() {
    let a = default_model().unwrap();
    let b = parse_osim(V4).unwrap();
    assert_eq!(a.muscles.len(), b.muscles.len());
    assert_eq!(a.coordinates.len(), b.coordinates.len());
    for (x, y) in a.coordinates.iter().zip(&b.coordinates) {
        assert_eq!(x.name, y.name);
        assert_eq!(x.locked, y.locked);
        assert_eq!(x.dof, y.dof);
    }
    for (x, y) in a.muscles.iter().zip(&b.muscles) {
        assert_eq!(x.name, y.name);
        assert!((x.max_isometric_force - y.max_isometric_force).abs() < 1e-12);
        assert_eq!(x.path.points.len(), y.path.points.len());
        for (p, q) in x.path.points.iter().zip(&y.path.points) {
            assert_eq!(p.body, q.body);
            match (&p.location, &q.location) {
                (PointLocation::Fixed(u), PointLocation::Fixed(v)) => {
                    assert!((*u - *v).length() < 1e-12)
                }
                (
                    PointLocation::Moving { coordinate: c1, .. },
                    PointLocation::Moving { coordinate: c2, .. },
                ) => assert_eq!(c1, c2),
                _ => panic!("point kinds differ in {}", x.name),
            }
        }
        for s in [0.6, 0.9, 1.0, 1.3] {
            assert!(
                (x.active_force_length.value(s) - y.active_force_length.value(s)).abs() < 1e-12
            );
        }
    }
    for (x, y) in a.joints.iter().zip(&b.joints) {
        assert!((x.center() - y.center()).length() < 1e-12);
    }
}

#[test]
fn unsupported_joint_is_a_typed_error_with_its_line() {
    let text = ocular_model::DEFAULT_MODEL_XML
        .replacen(
            "<WeldJoint name=\"skulljnt\">",
            "<PinJoint name=\"skulljnt\">",
            1,
        )
        .replacen("</WeldJoint>", "</PinJoint>", 1);
    match parse_osim(&text) {
        Err(ModelError::Unsupported {
            element, name, at, ..
        }) => {
            assert_eq!(element, "PinJoint");
            assert_eq!(name, "skulljnt");
            assert_eq!(at.line, 56);
        }
        other => panic!("expected Unsupported, got {other:?}"),
    }
}

#[test]
fn unknown_force_is_rejected_not_dropped() {
    let text = ocular_model::DEFAULT_MODEL_XML.replacen(
        "<CoordinateLimitForce name=\"rabductionForce\">",
        "<SpringGeneralizedForce name=\"x\"><coordinate>rab_ad_duction</coordinate></SpringGeneralizedForce><CoordinateLimitForce name=\"rabductionForce\">",
        1,
    );
    assert!(matches!(
        parse_osim(&text),
        Err(ModelError::Unsupported { element, .. }) if element == "SpringGeneralizedForce"
    ));
}

#[test]
fn contact_force_without_geometry_is_a_warning() {
    let text = ocular_model::DEFAULT_MODEL_XML.replacen(
        "<CoordinateLimitForce name=\"rabductionForce\">",
        "<HuntCrossleyForce name=\"contact\"><HuntCrossleyForce_ContactParametersSet><objects><HuntCrossleyForce_ContactParameters><geometry>ball_geom eye_geom</geometry></HuntCrossleyForce_ContactParameters></objects></HuntCrossleyForce_ContactParametersSet></HuntCrossleyForce><CoordinateLimitForce name=\"rabductionForce\">",
        1,
    );
    let m = parse_osim(&text).unwrap();
    assert_eq!(m.warnings.len(), 1, "{:?}", m.warnings);
}

#[test]
fn bad_number_names_its_element() {
    let text = ocular_model::DEFAULT_MODEL_XML.replacen(
        "<max_isometric_force>1.4709</max_isometric_force>",
        "<max_isometric_force>strong</max_isometric_force>",
        1,
    );
    assert!(matches!(
        parse_osim(&text),
        Err(ModelError::Parse { element, .. }) if element == "max_isometric_force"
    ));
}

#[test]
fn negative_force_is_invalid() {
    let text = ocular_model::DEFAULT_MODEL_XML.replacen(
        "<max_isometric_force>1.4709</max_isometric_force>",
        "<max_isometric_force>-1</max_isometric_force>",
        1,
    );
    assert!(matches!(
        parse_osim(&text),
        Err(ModelError::InvalidParameter {
            field: "max_isometric_force",
            ..
        })
    ));
}

#[test]
fn operating_range_of_the_curves_is_tabulated() {
    // The fast path must serve where this plant works: fibres 0.7–1.3 l_opt,
    // normalised fibre speeds within ±0.01 (v_max = 1000 l_opt/s).
    let m = default_model().unwrap();
    let mu = &m.muscles[0];
    let mut misses = 0;
    for i in 0..=600 {
        let x = 0.7 + 0.6 * i as f64 / 600.0;
        misses += !mu.active_force_length.is_tabulated_at(x) as usize;
        let v = -0.01 + 0.02 * i as f64 / 600.0;
        misses += !mu.force_velocity.is_tabulated_at(v) as usize;
    }
    assert!(misses < 12, "{misses} of 1202 samples fall back to Newton");
}

#[test]
fn a_second_wrap_object_on_a_path_is_rejected() {
    // Duplicate the first muscle's PathWrap.
    let first = ocular_model::DEFAULT_MODEL_XML.find("<PathWrap>").unwrap();
    let close = first
        + ocular_model::DEFAULT_MODEL_XML[first..]
            .find("</PathWrap>")
            .unwrap()
        + "</PathWrap>".len();
    let block = &ocular_model::DEFAULT_MODEL_XML[first..close];
    let text = format!(
        "{}{}{}",
        &ocular_model::DEFAULT_MODEL_XML[..close],
        block,
        &ocular_model::DEFAULT_MODEL_XML[close..]
    );
    assert!(matches!(
        parse_osim(&text),
        Err(ModelError::Unsupported { element, why, .. }) if element == "PathWrap" && why.contains("more than one")
    ));
}

/// The paper's model with elastic tendons, as tools/opensim_golden.py writes it.
fn variant(kind: &str) -> String {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../ocular-sim/tests/golden/compliant")
        .join(kind)
        .join("model.osim");
    std::fs::read_to_string(p).unwrap()
}

#[test]
fn elastic_tendon_curves_get_opensims_adjustments() {
    // Reference values printed by OpenSim 4.6 for rLR of each variant
    // (Millard2012EquilibriumMuscle.getActiveForceLengthCurve().calcValue etc.
    // after initSystem): the classic Hill model raises the active curve's floor
    // to 0.1 and the f_V slopes at v_max to half the near slopes; the damped
    // model keeps (or lowers) them at 0.
    let cases = [
        ("damped", 0.0, 0.0, 0.0028515625000000164),
        (
            "undamped",
            0.1,
            -0.024999999999999994,
            0.0076757812500000185,
        ),
    ];
    for (kind, fal_04, fv_m12, fv_m095) in cases {
        let m = parse_osim(&variant(kind)).unwrap();
        let mu = &m.muscles[0];
        assert_eq!(mu.name, "rLR");
        assert!(!mu.ignore_tendon_compliance);
        assert_eq!(mu.default_fiber_length, 0.1, "OpenSim's default");
        assert!(
            (mu.active_force_length.value(0.4) - fal_04).abs() < 1e-12,
            "{kind}"
        );
        assert!(
            (mu.force_velocity.value(-1.2) - fv_m12).abs() < 1e-12,
            "{kind}"
        );
        assert!(
            (mu.force_velocity.value(-0.95) - fv_m095).abs() < 1e-10,
            "{kind}"
        );
        assert_eq!(mu.fiber_damping, if kind == "damped" { 0.1 } else { 0.0 });
    }
}

#[test]
fn inverse_force_velocity_curve_equals_opensims() {
    // OpenSim 4.6: ForceVelocityInverseCurve(0.125, 0.25, 5, 0.075, 0.15, 1.4,
    // 0.6, 0.9).calcValue / calcDerivative(x, 1) — the curve the undamped
    // variant's muscles build.
    let m = parse_osim(&variant("undamped")).unwrap();
    let inv = m.muscles[0].force_velocity_inverse.as_ref().unwrap();
    let reference = [
        (-0.1, -1.8, 8.0),
        (0.0, -1.0, 8.000000000000009),
        (0.02, -0.8950001618528395, 3.9996102178299835),
        (0.3, -0.33340490864679473, 1.0032729660239192),
        (0.9, -0.020293478824283097, 0.20940370007575917),
        (1.0, 0.0, 0.20000000000000004),
        (1.2, 0.07273845711678531, 0.9857784722800133),
        (1.39, 0.9083370087008298, 6.676102594591865),
        (1.5, 2.333333333333335, 13.333333333333334),
    ];
    for (x, y, dy) in reference {
        let c = inv.eval(x);
        assert!(
            (c.value - y).abs() < 1e-9,
            "f_V⁻¹({x}) = {} vs {y}",
            c.value
        );
        assert!(
            (c.slope - dy).abs() < 1e-6 * dy.abs().max(1.0),
            "slope at {x}"
        );
    }
    // And it inverts the muscle's own curve between the near-v_max points.
    let fv = &m.muscles[0].force_velocity;
    for k in 0..=36 {
        let v = -0.9 + 0.05 * k as f64;
        assert!((inv.value(fv.value(v)) - v).abs() < 1e-9, "v = {v}");
    }
    // Rigid tendons need no inverse.
    assert!(default_model().unwrap().muscles[0]
        .force_velocity_inverse
        .is_none());
}

#[test]
fn classic_hill_model_below_minimum_activation_001_is_invalid() {
    // OpenSim refuses it: the fibre-velocity equation is singular at a = 0.
    let xml = variant("undamped").replace(
        "<minimum_activation>0.01</minimum_activation>",
        "<minimum_activation>0.001</minimum_activation>",
    );
    match parse_osim(&xml) {
        Err(ModelError::InvalidParameter { owner, field, .. }) => {
            assert_eq!(owner, "rLR");
            assert_eq!(field, "minimum_activation");
        }
        other => panic!("expected InvalidParameter, got {other:?}"),
    }
    // An elastic tendon needs a slack length to measure its strain against.
    let xml = variant("damped").replacen(
        "<tendon_slack_length>0.0084</tendon_slack_length>",
        "<tendon_slack_length>0</tendon_slack_length>",
        1,
    );
    assert!(matches!(
        parse_osim(&xml),
        Err(ModelError::InvalidParameter {
            field: "tendon_slack_length",
            ..
        })
    ));
    // With damping the same activation floor is fine.
    let damped = variant("damped");
    assert!(damped.contains("<minimum_activation>0.001</minimum_activation>"));
    parse_osim(&damped).unwrap();
}

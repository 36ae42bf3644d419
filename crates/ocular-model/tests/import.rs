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

fn upat_text() -> String {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models/upat/UPAT_Eye_Model_Passive_Pulleys_v4.osim");
    std::fs::read_to_string(p).unwrap()
}

#[test]
fn the_upat_model_imports_with_its_custom_joints_couplings_and_tissue() {
    use ocular_model::JointRotation;
    let m = parse_osim(&upat_text()).unwrap();
    assert_eq!(m.muscles.len(), 6);
    assert_eq!(m.joints.len(), 2);
    let right = &m.joints[0];
    let JointRotation::Axes(axes) = &right.rotation else {
        panic!("a CustomJoint")
    };
    // rotation1 about y (add_abd), rotation2 about z, rotation3 about x.
    assert_eq!(axes.axes, [glam::DVec3::Y, glam::DVec3::Z, glam::DVec3::X]);
    assert_eq!(axes.coordinate, [0, 1, 2]);
    assert_eq!(axes.mobility, [0, 1, 2]);
    assert_eq!(right.follows, None);
    // The left eye follows the right through three couplers, 62 mm to its side.
    assert_eq!(m.joints[1].follows, Some(0));
    assert!((m.joints[1].center() - glam::DVec3::new(0.0, 0.0, -0.062)).length() < 1e-15);
    for name in ["l_eye_add_abd", "l_eye_sup_inf", "l_eye_inc_exc"] {
        let c = &m.coordinates[m.coordinate_index(name).unwrap()];
        let cp = c.coupling.as_ref().expect("coupled");
        let r = name.replacen("l_", "r_", 1);
        assert_eq!(cp.independent, m.coordinate_index(&r).unwrap());
        assert_eq!(cp.scale, 1.0);
        assert_eq!(cp.function.value(0.3), 0.3);
    }
    assert_eq!(m.expression_forces.len(), 3);
    let f = &m.expression_forces[0];
    assert_eq!(m.coordinates[f.coordinate].name, "r_eye_add_abd");
    // -0.002225 q - 34.5297e-4 q^3 - 0.002 qdot, by hand at q = 0.2, qdot = 1.
    let want = -0.002225 * 0.2 - 34.5297 * 0.0001 * 0.008 - 0.002;
    assert!((f.expression.eval(&[0.2, 1.0]) - want).abs() < 1e-15);
    // Its wrap objects are spheres written as ellipsoids of 12 mm.
    assert_eq!(m.wrap_spheres.len(), 2);
    assert!(m
        .wrap_spheres
        .iter()
        .all(|w| w.ellipsoid && w.radius == 0.012));
    // The plugin controller is ignored, with a warning naming it.
    assert!(m
        .warnings
        .iter()
        .any(|w| w.contains("FixationController") && w.contains("line 546")));
    // Its empty curve properties take OpenSim's defaults.
    assert!(m.muscles.iter().all(|mu| mu.ignore_tendon_compliance));
}

#[test]
fn the_upat_rotation_is_the_body_fixed_product_of_its_axes() {
    let m = parse_osim(&upat_text()).unwrap();
    let q = glam::DVec3::new(0.3, -0.2, 0.1);
    let r = m.joints[0].rotation_fm(q);
    let want = glam::DMat3::from_rotation_y(0.3)
        * glam::DMat3::from_rotation_z(-0.2)
        * glam::DMat3::from_rotation_x(0.1);
    assert!((r - want).abs_diff_eq(glam::DMat3::ZERO, 1e-15));
}

#[test]
fn the_velocity_map_matches_finite_differences() {
    use ocular_model::JointRotation;
    let m = parse_osim(&upat_text()).unwrap();
    let JointRotation::Axes(axes) = &m.joints[0].rotation else {
        panic!()
    };
    let (q, qd) = (
        glam::DVec3::new(0.3, -0.2, 0.1),
        glam::DVec3::new(2.0, -1.0, 0.5),
    );
    let k = axes.kinematics(q);
    let (h, bias) = k.velocity_map(axes, qd);
    // ω from R(q + ε q̇) Rᵀ(q − ε q̇) / 2ε, skew part.
    let eps = 1e-6;
    let r = |t: f64| axes.kinematics(q + qd * t).rotation;
    let w_of = |t: f64| {
        let d = (r(t + eps) - r(t - eps)) * (1.0 / (2.0 * eps));
        let s = d * r(t).transpose();
        glam::DVec3::new(s.y_axis.z, s.z_axis.x, s.x_axis.y)
    };
    let w = h * qd;
    assert!((w - w_of(0.0)).length() < 1e-8, "{w} vs {}", w_of(0.0));
    // ω̇ at q̈ = 0 is the bias (rotation k driven by coordinate k: exact).
    let wdot = (w_of(1e-4) - w_of(-1e-4)) / 2e-4;
    assert!((bias - wdot).length() < 1e-6, "{bias} vs {wdot}");
}

#[test]
fn unsupported_parts_of_the_upat_model_are_typed_errors_with_their_lines() {
    // A true ellipsoid.
    let text = upat_text().replacen(
        "<dimensions> 0.012 0.012 0.012</dimensions>",
        "<dimensions> 0.012 0.011 0.012</dimensions>",
        1,
    );
    match parse_osim(&text) {
        Err(ModelError::Unsupported {
            element, name, at, ..
        }) => {
            assert_eq!(
                (element.as_str(), name.as_str()),
                ("WrapEllipsoid", "right_eye_wrap")
            );
            assert_eq!(at.line, 158);
        }
        other => panic!("expected Unsupported, got {other:?}"),
    }
    // A bad expression.
    let text = upat_text().replacen(
        "-1*0.002*qdot</expression>",
        "-1*0.002*qdot+</expression>",
        1,
    );
    match parse_osim(&text) {
        Err(ModelError::Expression { name, at, .. }) => {
            assert_eq!(name, "add_adb_tissue");
            assert_eq!(at.line, 1432);
        }
        other => panic!("expected Expression, got {other:?}"),
    }
    // Only one of the left eye's coordinates coupled.
    let text = upat_text().replacen(
        "<isEnforced>true</isEnforced>",
        "<isEnforced>false</isEnforced>",
        1,
    );
    match parse_osim(&text) {
        Err(ModelError::Unsupported { element, .. }) => {
            assert_eq!(element, "CoordinateCouplerConstraint")
        }
        other => panic!("expected Unsupported, got {other:?}"),
    }
    // A translation driven by a coordinate.
    let text = upat_text().replacen(
        "<coordinates></coordinates>\n\t\t\t\t\t\t\t<!--Rotation or translation axis for the transform.-->\n\t\t\t\t\t\t\t<axis>1 0 0</axis>\n\t\t\t\t\t\t\t<!--Transform function of the generalized coordinates used to        represent the amount of displacement along a specified axis.-->\n\t\t\t\t\t\t\t<Constant name=\"function\">",
        "<coordinates>r_eye_add_abd</coordinates>\n\t\t\t\t\t\t\t<axis>1 0 0</axis>\n\t\t\t\t\t\t\t<LinearFunction name=\"function\"><coefficients>1 0</coefficients></LinearFunction><Constant name=\"unused\">",
        1,
    );
    assert_ne!(text, upat_text());
    match parse_osim(&text) {
        Err(ModelError::Unsupported { element, why, .. }) => {
            assert_eq!(element, "TransformAxis");
            assert!(why.contains("translations"), "{why}");
        }
        other => panic!("expected Unsupported, got {other:?}"),
    }
}

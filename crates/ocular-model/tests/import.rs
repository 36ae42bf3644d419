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

//! Clinical variants: parsing, each edit against its definition, errors.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use ocular_model::{parse_osim, PointLocation, DEFAULT_MODEL_V4_XML};
use ocular_sim::variant::{apply, parse_spec, parse_specs, Edit, VariantError};
use ocular_sim::Data;

fn edited(specs: &[&str]) -> ocular_model::Model {
    apply(DEFAULT_MODEL_V4_XML, &parse_specs(specs).unwrap())
        .unwrap()
        .model
}

fn base() -> ocular_model::Model {
    parse_osim(DEFAULT_MODEL_V4_XML).unwrap()
}

#[test]
fn the_v4_form_of_the_paper_model_simulates_as_the_embedded_model() {
    let (a, b) = (base(), ocular_model::default_model().unwrap());
    let (mut da, mut db) = (Data::new(&a), Data::new(&b));
    let mut load =
        ocular_sim::load::BenchLoad::new(ocular_sim::load::XorShift64::episode(0), 12, 0.05);
    for _ in 0..40 {
        let u = load.next_step().to_vec();
        da.set_excitations(&a, &u).unwrap();
        db.set_excitations(&b, &u).unwrap();
        ocular_sim::step(&a, &mut da).unwrap();
        ocular_sim::step(&b, &mut db).unwrap();
    }
    assert_eq!(da.state(), db.state());
}

#[test]
fn specs_parse_and_nerve_presets_name_their_muscles() {
    let v = parse_spec("weaken:rLR:0.5").unwrap();
    assert_eq!(
        (v[0].muscle.as_str(), &v[0].edit),
        ("rLR", &Edit::Weaken(0.5))
    );
    let v = parse_spec("recess:lMR:5").unwrap();
    assert_eq!(v[0].edit, Edit::Recess(5e-3));
    let names = |s: &str| -> Vec<String> {
        parse_spec(s)
            .unwrap()
            .into_iter()
            .map(|v| v.muscle)
            .collect()
    };
    assert_eq!(names("cn3:right"), ["rMR", "rSR", "rIR", "rIO"]);
    assert_eq!(names("cn4:left"), ["lSO"]);
    assert_eq!(names("cn6:right"), ["rLR"]);
    for v in parse_spec("cn3:left").unwrap() {
        assert_eq!(v.edit, Edit::Palsy);
        assert_eq!(v.spec, "cn3:left");
    }
    // Display gives a spec that parses back.
    for s in [
        "weaken:rSR:0.25",
        "palsy:lIO",
        "resect:rMR:4.5",
        "recess:lLR:6",
    ] {
        let v = parse_spec(s).unwrap().remove(0);
        assert_eq!(v.to_string(), s);
    }
    for bad in [
        "weaken:rLR",
        "weaken:rLR:0",
        "weaken:rLR:-2",
        "weaken:rLR:nan",
        "weaken:rLR:inf",
        "resect:rMR:x",
        "recess:rMR:0",
        "cn6:middle",
        "cn5:right",
        "palsy:",
        "",
        "shorten:rMR:3",
    ] {
        let e = parse_spec(bad).unwrap_err();
        assert!(matches!(e, VariantError::Spec { .. }), "{bad}: {e}");
        assert!(e.to_string().contains(&format!("'{bad}'")), "{e}");
    }
    let e = apply(
        DEFAULT_MODEL_V4_XML,
        &parse_specs(&["weaken:rXX:0.5"]).unwrap(),
    )
    .unwrap_err();
    assert!(matches!(e, VariantError::UnknownMuscle { .. }), "{e}");
    assert!(e.to_string().contains("rLR, rMR"), "{e}");
}

#[test]
fn weakening_scales_the_maximum_force_of_that_muscle_only() {
    let (a, b) = (base(), edited(&["weaken:rLR:0.3", "weaken:rLR:0.5"]));
    for (x, y) in a.muscles.iter().zip(&b.muscles) {
        if x.name == "rLR" {
            assert_eq!(y.max_isometric_force, x.max_isometric_force * 0.3 * 0.5);
            let mut z = y.clone();
            z.max_isometric_force = x.max_isometric_force;
            assert_eq!(&z, x);
        } else {
            assert_eq!(x, y);
        }
    }
}

#[test]
fn a_palsied_muscle_is_never_excited_and_keeps_its_passive_force() {
    let (healthy, palsied) = (base(), edited(&["cn6:right"]));
    let i = healthy.muscle_index("rLR").unwrap();
    assert!(palsied.muscles[i].palsied());
    assert_eq!(palsied.muscles.iter().filter(|m| m.palsied()).count(), 1);
    // Full excitation of every muscle for 0.5 s; the palsied one is given 0
    // in the healthy model, and both start at rest.
    let mut u = vec![1.0; 12];
    let mut a = Data::new(&palsied);
    a.set_excitations(&palsied, &u).unwrap();
    assert_eq!(a.excitations()[i], 0.0);
    u[i] = 0.0;
    let mut b = Data::new(&healthy);
    let mut rest = b.state().to_vec();
    rest[2 * healthy.dof_count() + i] = healthy.muscles[i].minimum_activation;
    b.set_state(&rest).unwrap();
    b.set_excitations(&healthy, &u).unwrap();
    for _ in 0..50 {
        ocular_sim::step(&palsied, &mut a).unwrap();
        ocular_sim::step(&healthy, &mut b).unwrap();
    }
    a.refresh(&palsied);
    b.refresh(&healthy);
    let (ma, mb) = (a.muscle(i), b.muscle(i));
    assert!((ma.activation - palsied.muscles[i].minimum_activation).abs() < 1e-9);
    assert!(mb.activation < 2e-3);
    // The palsied lateral rectus is stretched by the medial's pull: its
    // force is passive and equal to the healthy one left unexcited.
    assert!(ma.tendon_force > 0.0);
    assert!(
        (ma.tendon_force - mb.tendon_force).abs() <= 1e-9 * mb.tendon_force.abs(),
        "{} vs {}",
        ma.tendon_force,
        mb.tendon_force
    );
    // Out of [0, 1] is still an error.
    u[i] = 1.5;
    assert!(a.set_excitations(&palsied, &u).is_err());
}

#[test]
fn resection_shortens_the_tendon_then_the_fibre() {
    let m0 = base();
    let i = m0.muscle_index("rMR").unwrap();
    let l_ts = m0.muscles[i].tendon_slack_length;
    let m = edited(&["resect:rMR:2"]);
    assert!((m.muscles[i].tendon_slack_length - (l_ts - 2e-3)).abs() < 1e-15);
    assert_eq!(
        m.muscles[i].optimal_fiber_length,
        m0.muscles[i].optimal_fiber_length
    );

    // 5 mm on a 3.8 mm tendon: 0.1 mm of tendon stays, 1.3 mm of fibre goes.
    let m = edited(&["resect:rMR:5"]);
    let mut d = Data::new(&m0);
    d.refresh(&m0);
    let l_f0 = d.muscle(i).fiber_length;
    let taken = 5e-3 - (l_ts - 1e-4);
    assert!((m.muscles[i].tendon_slack_length - 1e-4).abs() < 1e-15);
    let want = m0.muscles[i].optimal_fiber_length * (1.0 - taken / l_f0);
    assert!((m.muscles[i].optimal_fiber_length - want).abs() < 1e-15);
    // The shorter unit pulls harder at the same pose.
    let mut d5 = Data::new(&m);
    d5.refresh(&m);
    assert!(d5.muscle(i).tendon_force > d.muscle(i).tendon_force);

    let e = apply(
        DEFAULT_MODEL_V4_XML,
        &parse_specs(&["resect:rMR:30"]).unwrap(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("half or more"), "{e}");
}

#[test]
fn recession_moves_the_insertion_along_the_globe_towards_the_pulley() {
    let m0 = base();
    let i = m0.muscle_index("rMR").unwrap();
    let m = edited(&["recess:rMR:5"]);
    let fixed = |m: &ocular_model::Model| match m.muscles[i].path.points.last().unwrap().location {
        PointLocation::Fixed(p) => p,
        _ => panic!("moving insertion"),
    };
    let (p0, p1) = (fixed(&m0), fixed(&m));
    // Same distance from the centre, an arc of 5 mm there, further back.
    assert!((p0.length() - p1.length()).abs() < 1e-15);
    let arc = p0.angle_between(p1) * p0.length();
    assert!((arc - 5e-3).abs() < 1e-12, "arc {arc}");
    assert!(p1.x < p0.x);
    // The unit is shorter at the default pose by about the arc: the muscle
    // slackens, so it pulls less.
    let (mut d0, mut d1) = (Data::new(&m0), Data::new(&m));
    d0.refresh(&m0);
    d1.refresh(&m);
    let shorter = d0.path(i).length - d1.path(i).length;
    assert!((shorter - 5e-3).abs() < 0.5e-3, "shorter by {shorter}");
    assert!(d1.muscle(i).tendon_force < d0.muscle(i).tendon_force);
    // Everything else is as it was.
    for (j, (x, y)) in m0.muscles.iter().zip(&m.muscles).enumerate() {
        if j != i {
            assert_eq!(x, y);
        }
    }
    // The medial rectus inserts ~ 10 mm in front of the equator.
    let e = apply(
        DEFAULT_MODEL_V4_XML,
        &parse_specs(&["recess:rMR:14"]).unwrap(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("equator"), "{e}");
    let e = apply(
        DEFAULT_MODEL_V4_XML,
        &parse_specs(&["recess:rSO:60"]).unwrap(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("beneath"), "{e}");
    // Every muscle of the paper's model takes a 3 mm recession.
    for name in [
        "rLR", "rMR", "rSR", "rIR", "rSO", "rIO", "lLR", "lSO", "lIO",
    ] {
        apply(
            DEFAULT_MODEL_V4_XML,
            &parse_specs(&[format!("recess:{name}:3")]).unwrap(),
        )
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

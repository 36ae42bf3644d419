//! OpenSim's (Lepton's) expression syntax against hand-computed values.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use ocular_model::expr::{Expr, ExprError, FUNCTIONS};

fn val(text: &str, q: f64, qdot: f64) -> f64 {
    Expr::parse(text, &["q", "qdot"]).unwrap().eval(&[q, qdot])
}

#[test]
fn the_upatras_orbital_tissue_by_hand() {
    // The Upatras model's ExpressionBasedCoordinateForce.
    let e = "-0.002225*q-34.5297*0.0001*q^3-1*0.002*qdot";
    let (q, qdot) = (0.3, -1.5);
    let by_hand = -0.002225 * q - 34.5297 * 0.0001 * q * q * q - 0.002 * qdot;
    assert!((val(e, q, qdot) - by_hand).abs() < 1e-15);
    assert_eq!(
        val(" - 0.002225 * q ", 2.0, 0.0),
        -0.00445,
        "whitespace is ignored"
    );
}

#[test]
fn precedence_and_associativity_are_leptons() {
    assert_eq!(
        val("-2^2", 0.0, 0.0),
        -4.0,
        "unary minus binds looser than ^"
    );
    assert_eq!(val("2^3^2", 0.0, 0.0), 512.0, "^ is right-associative");
    assert_eq!(val("2^-1", 0.0, 0.0), 0.5);
    assert_eq!(val("3*-q", 2.0, 0.0), -6.0);
    assert_eq!(val("1-2-3", 0.0, 0.0), -4.0);
    assert_eq!(val("8/4/2", 0.0, 0.0), 1.0);
    assert_eq!(val("1+2*3^2", 0.0, 0.0), 19.0);
    assert_eq!(val("(1+2)*3", 0.0, 0.0), 9.0);
    assert_eq!(val("--q", 5.0, 0.0), 5.0);
    assert_eq!(val("1.5e-3*1E3", 0.0, 0.0), 1.5);
    assert_eq!(val(".5+q", 1.0, 0.0), 1.5);
}

#[test]
fn every_function_by_hand() {
    let x: f64 = 0.4;
    let cases: [(&str, f64); 25] = [
        ("sqrt(q)", x.sqrt()),
        ("exp(q)", x.exp()),
        ("log(q)", x.ln()),
        ("sin(q)", x.sin()),
        ("cos(q)", x.cos()),
        ("sec(q)", 1.0 / x.cos()),
        ("csc(q)", 1.0 / x.sin()),
        ("tan(q)", x.tan()),
        ("cot(q)", 1.0 / x.tan()),
        ("asin(q)", x.asin()),
        ("acos(q)", x.acos()),
        ("atan(q)", x.atan()),
        ("sinh(q)", x.sinh()),
        ("cosh(q)", x.cosh()),
        ("tanh(q)", x.tanh()),
        // erf(0.4) = 0.428392355046668 (Abramowitz & Stegun, table 7.1).
        ("erf(q)", 0.428_392_355_046_668),
        ("erfc(q)", 1.0 - 0.428_392_355_046_668),
        ("step(q-0.4)", 1.0),
        ("delta(q)", 0.0),
        ("square(q)", 0.16),
        ("cube(q)", 0.064),
        ("recip(q)", 2.5),
        ("min(q,qdot)", -1.0),
        ("max(q,qdot)", 0.4),
        ("abs(qdot)", 1.0),
    ];
    for ((name, _), (text, want)) in FUNCTIONS.iter().zip(cases) {
        assert!(text.starts_with(name), "{text} checks {name}");
        let got = val(text, x, -1.0);
        assert!((got - want).abs() < 1e-13, "{text}: {got} != {want}");
    }
    assert_eq!(val("step(-1e-300)", 0.0, 0.0), 0.0);
    assert_eq!(val("delta(q)", 0.0, 0.0), 1.0);
}

#[test]
fn bad_expressions_are_errors_that_say_where() {
    let e = |t: &str| Expr::parse(t, &["q", "qdot"]).unwrap_err();
    assert!(matches!(e("q*"), ExprError::Syntax { at: 2, .. }));
    assert!(matches!(e("(q"), ExprError::Syntax { .. }));
    assert!(matches!(e("q)"), ExprError::Syntax { at: 1, .. }));
    assert!(
        matches!(e("+q"), ExprError::Syntax { at: 0, .. }),
        "no unary plus"
    );
    assert!(matches!(e("1e+"), ExprError::Syntax { .. }));
    assert!(matches!(e("1.2.3"), ExprError::Syntax { .. }));
    assert!(matches!(e("a=q;a"), ExprError::Syntax { .. }));
    assert!(matches!(e("pi*q"), ExprError::UnknownVariable { ref name, .. } if name == "pi"));
    assert!(matches!(e("atan2(q,qdot)"), ExprError::Function { .. }));
    assert!(matches!(e("min(q)"), ExprError::Function { .. }));
    assert!(matches!(e(""), ExprError::Syntax { .. }));
    let deep = format!("{}q{}", "(".repeat(10), ")".repeat(10));
    assert_eq!(val(&deep, 3.0, 0.0), 3.0);
    let sum = (0..70).map(|_| "(1+").collect::<String>() + "1" + &")".repeat(70);
    assert!(
        Expr::parse(&sum, &[]).is_err(),
        "deeper than the evaluation stack"
    );
    let msg = e("q*").to_string();
    assert!(msg.contains("q*") && msg.contains("character 2"), "{msg}");
}

//! The paper's trained actor gives the paper code's actions.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use ocular_rl::JEyeRLActor;

#[test]
fn jeyerl_actor_reproduces_the_golden_actions() {
    let text = include_str!("../../../models/jeyerl/jEyeRL_actor_golden.json");
    let g: serde_json::Value = serde_json::from_str(text).unwrap();
    let obs = g["observations"].as_array().unwrap();
    let act = g["actions"].as_array().unwrap();
    assert_eq!(obs.len(), 64);
    let actor = JEyeRLActor::paper().unwrap();
    let mut worst = 0.0f32;
    for (o, a) in obs.iter().zip(act) {
        let o: Vec<f32> = o
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        let ours = actor.act(&o).unwrap();
        for (x, y) in ours.iter().zip(a.as_array().unwrap()) {
            worst = worst.max((x - y.as_f64().unwrap() as f32).abs());
        }
    }
    assert!(worst < 1e-5, "largest action difference {worst}");
}

#[test]
fn bad_observations_and_files_are_errors() {
    let actor = JEyeRLActor::paper().unwrap();
    assert!(actor.act(&[0.0; 26]).is_err());
    let mut o = [0.1f32; 27];
    o[4] = f32::NAN;
    assert!(actor.act(&o).is_err());
    assert!(JEyeRLActor::from_safetensors(b"not a tensor file").is_err());
    assert!(JEyeRLActor::load(std::path::Path::new("/nonexistent.safetensors")).is_err());
}

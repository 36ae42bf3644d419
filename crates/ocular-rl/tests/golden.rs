//! The paper's trained actor gives the paper code's actions.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use ocular_rl::JEyeRLActor;

mod support;

#[test]
fn jeyerl_actor_reproduces_the_golden_actions() {
    assert_eq!(support::golden_pairs().len(), 64);
    let actor = JEyeRLActor::paper().unwrap();
    let worst = support::worst_golden_difference(|o| actor.act(o).unwrap().to_vec());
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

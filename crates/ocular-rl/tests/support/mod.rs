//! What several test files share.

#![allow(clippy::unwrap_used, dead_code)]

/// The paper code's observation/action pairs shipped with its trained actor.
pub fn golden_pairs() -> Vec<(Vec<f32>, Vec<f32>)> {
    let text = include_str!("../../../../models/jeyerl/jEyeRL_actor_golden.json");
    let g: serde_json::Value = serde_json::from_str(text).unwrap();
    let floats = |v: &serde_json::Value| -> Vec<f32> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect()
    };
    g["observations"]
        .as_array()
        .unwrap()
        .iter()
        .zip(g["actions"].as_array().unwrap())
        .map(|(o, a)| (floats(o), floats(a)))
        .collect()
}

/// The largest difference between `act`'s actions and the golden ones.
pub fn worst_golden_difference(act: impl Fn(&[f32]) -> Vec<f32>) -> f32 {
    let mut worst = 0.0f32;
    for (o, a) in golden_pairs() {
        for (x, y) in act(&o).iter().zip(&a) {
            worst = worst.max((x - y).abs());
        }
    }
    worst
}

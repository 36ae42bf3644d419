//! The hand-written critic network against burn's autodiff and against
//! Adam's and Polyak's equations.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use burn::tensor::{Tensor, TensorData};
use ocular_rl::ddpg::{device, CRITIC_SIZES};
use ocular_rl::mlp::{grads_for, Adam, Mlp, Tape};
use ocular_rl::nets::{Critic, Init, ACT_DIM, OBS_DIM};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn batch(rng: &mut ChaCha8Rng, n: usize, d: usize) -> Vec<f32> {
    (0..n * d).map(|_| rng.random_range(-1.0..1.0)).collect()
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

fn close(ours: &[f32], want: &[f32], tol: f32, what: &str) {
    assert_eq!(ours.len(), want.len(), "{what}: lengths");
    let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
    for (i, (a, b)) in ours.iter().zip(want).enumerate() {
        assert!(
            (a - b).abs() <= tol * scale,
            "{what}[{i}]: {a} vs {b} (scale {scale})"
        );
    }
}

/// The critic at the paper's sizes: output, every parameter gradient and the
/// action gradient equal those of burn's autodiff for the same weights.
#[test]
fn critic_matches_burn_autodiff() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let dev = device();
    let critic = Critic::new(&mut Init::new(&mut rng, 0, &dev));
    let mlp = Mlp::import(&CRITIC_SIZES, &critic.export()).unwrap();
    let n = 16;
    let obs = batch(&mut rng, n, OBS_DIM);
    let act = batch(&mut rng, n, ACT_DIM);
    let w: Vec<f32> = batch(&mut rng, n, 1);

    // burn: loss = Σ wₖ·Q(sₖ, aₖ), gradients by autodiff.
    let a_t =
        Tensor::<2>::from_data(TensorData::new(act.clone(), [n, ACT_DIM]), &dev).require_grad();
    let s_t = Tensor::<2>::from_data(TensorData::new(obs.clone(), [n, OBS_DIM]), &dev);
    let w_t = Tensor::<2>::from_data(TensorData::new(w.clone(), [n, 1]), &dev);
    let q = critic.forward(s_t, a_t.clone());
    let q_burn = values(q.clone().inner());
    let g = (q * w_t).sum().backward();
    let grads_burn = critic.export_grads(&g);
    let dqda_burn = values(a_t.grad(&g).unwrap());

    let mut tape = Tape::default();
    tape.prepare(&mlp, n);
    tape.set_input(0, OBS_DIM, &obs);
    tape.set_input(OBS_DIM, ACT_DIM, &act);
    mlp.forward(&mut tape);
    close(tape.output(), &q_burn, 1e-5, "Q");
    let mut grads = grads_for(&CRITIC_SIZES);
    let actions = OBS_DIM..OBS_DIM + ACT_DIM;
    mlp.backward(&mut tape, &w, Some(&mut grads), Some(actions.clone()));
    let mut dqda = Vec::new();
    tape.input_grad(actions, &mut dqda);
    close(&dqda, &dqda_burn, 1e-5, "dQ/da");
    let ours = mlp.export_grads(&grads);
    assert_eq!(ours.len(), grads_burn.len());
    for (name, (shape, v)) in &grads_burn {
        assert_eq!(&ours[name].0, shape, "{name}");
        close(&ours[name].1, v, 1e-5, name);
    }
}

/// The input gradient against central differences, on a small net in f32.
#[test]
fn input_gradient_matches_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let sizes = [5, 7, 6, 1];
    let mut mlp = Mlp::zeros(&sizes);
    for p in mlp.params.w.iter_mut().chain(mlp.params.b.iter_mut()) {
        p.iter_mut().for_each(|v| *v = rng.random_range(-0.8..0.8));
    }
    let n = 3;
    let x = batch(&mut rng, n, 5);
    let q = |x: &[f32]| -> f64 {
        let mut t = Tape::default();
        t.prepare(&mlp, n);
        t.set_input(0, 5, x);
        mlp.forward(&mut t);
        t.output().iter().map(|&v| f64::from(v)).sum()
    };
    let mut t = Tape::default();
    t.prepare(&mlp, n);
    t.set_input(0, 5, &x);
    mlp.forward(&mut t);
    mlp.backward(&mut t, &[1.0; 3], None, Some(0..5));
    let mut g = Vec::new();
    t.input_grad(0..5, &mut g);
    for k in 0..x.len() {
        let h = 1e-2f32;
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[k] += h;
        xm[k] -= h;
        let fd = (q(&xp) - q(&xm)) / (2.0 * f64::from(h));
        assert!(
            (f64::from(g[k]) - fd).abs() < 2e-3,
            "x[{k}]: {} vs {fd}",
            g[k]
        );
    }
}

/// Matrix products split over threads give the same bits as on one thread.
#[test]
fn results_do_not_depend_on_the_thread_count() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let critic = Critic::new(&mut Init::new(&mut rng, 0, &device()));
    let mlp = Mlp::import(&CRITIC_SIZES, &critic.export()).unwrap();
    let n = 64;
    let x = batch(&mut rng, n, OBS_DIM + ACT_DIM);
    let dout = batch(&mut rng, n, 1);
    let run = |threads: usize| {
        let mut t = Tape::default();
        t.set_threads(threads);
        t.prepare(&mlp, n);
        t.set_input(0, OBS_DIM + ACT_DIM, &x);
        mlp.forward(&mut t);
        let q = t.output().to_vec();
        let mut g = grads_for(&CRITIC_SIZES);
        mlp.backward(
            &mut t,
            &dout,
            Some(&mut g),
            Some(OBS_DIM..OBS_DIM + ACT_DIM),
        );
        let mut da = Vec::new();
        t.input_grad(OBS_DIM..OBS_DIM + ACT_DIM, &mut da);
        (q, g, da)
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let one = run(1);
    let two = pool.install(|| run(2));
    assert!(one == two, "one and two threads differ");
}

/// Two Adam steps against PyTorch's update written out in f64.
#[test]
fn adam_matches_pytorch_equations() {
    let sizes = [2, 1];
    let mut net = Mlp::zeros(&sizes);
    net.params.w[0] = vec![0.5, -0.3];
    net.params.b[0] = vec![0.1];
    let (lr, b1, b2, eps) = (0.01f64, 0.9f64, 0.999f64, 1e-8f64);
    let mut adam = Adam::new(net.layers(), [0.9, 0.999], 1e-8);
    let mut p = [0.5f64, -0.3, 0.1];
    let (mut m, mut v) = ([0.0f64; 3], [0.0f64; 3]);
    for (t, g) in [[1.0f32, 2.0, 1.0], [3.0, -1.0, 0.5]]
        .into_iter()
        .enumerate()
    {
        let mut grads = grads_for(&sizes);
        grads.w[0] = vec![g[0], g[1]];
        grads.b[0] = vec![g[2]];
        adam.apply(&mut net.params, &grads, lr);
        let t = (t + 1) as i32;
        for k in 0..3 {
            let g = f64::from(g[k]);
            m[k] = b1 * m[k] + (1.0 - b1) * g;
            v[k] = b2 * v[k] + (1.0 - b2) * g * g;
            let denom = v[k].sqrt() / (1.0 - b2.powi(t)).sqrt() + eps;
            p[k] -= lr / (1.0 - b1.powi(t)) * m[k] / denom;
        }
    }
    let ours = [net.params.w[0][0], net.params.w[0][1], net.params.b[0][0]];
    for (a, b) in ours.iter().zip(p) {
        assert!((f64::from(*a) - b).abs() < 1e-6, "{a} vs {b}");
    }
    assert_eq!(adam.step, 2);
    // Saved moments restore the same optimiser.
    let (t, step) = adam.export();
    let back = Adam::import(net.layers(), [0.9, 0.999], 1e-8, &t, step).unwrap();
    assert_eq!(back, adam);
}

#[test]
fn soft_update_is_polyak_averaging_and_import_checks_shapes() {
    let sizes = [3, 4, 1];
    let mut a = Mlp::zeros(&sizes);
    let mut b = Mlp::zeros(&sizes);
    a.params.w[0].iter_mut().for_each(|v| *v = 1.0);
    b.params.w[0].iter_mut().for_each(|v| *v = 3.0);
    b.params.b[1] = vec![2.0];
    a.soft_update(&b, 0.25, 1);
    assert!(a.params.w[0].iter().all(|&v| v == 1.5));
    assert_eq!(a.params.b[1], vec![0.5]);

    let mut t = a.export();
    assert!(Mlp::import(&sizes, &t).is_ok());
    t.get_mut("model.2.weight").unwrap().0 = vec![4, 1];
    assert!(Mlp::import(&sizes, &t).is_err());
    let mut t = a.export();
    t.get_mut("model.0.bias").unwrap().1[0] = f32::NAN;
    assert!(Mlp::import(&sizes, &t).is_err());
    t.remove("model.0.bias");
    assert!(Mlp::import(&sizes, &t).is_err());
}

/// The hand-written actor against burn's: the same actions (on the paper's
/// weights and on random ones) and the same parameter gradients.
#[test]
fn actor_matches_burn_autodiff() {
    use ocular_rl::actor::{ActorNet, ActorTape};
    use ocular_rl::nets::Actor;
    use ocular_rl::{store, JEYERL_ACTOR_SAFETENSORS};
    let dev = device();
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let (paper, _) = store::from_bytes(JEYERL_ACTOR_SAFETENSORS).unwrap();
    let random = Actor::new(&mut Init::new(&mut rng, 0, &dev)).export();
    for (what, weights) in [("paper", paper), ("random", random)] {
        let burn = Actor::import(&weights, &mut Init::new(&mut rng, 0, &dev)).unwrap();
        let ours = ActorNet::import(&weights).unwrap();
        assert_eq!(ours.export(), weights, "{what}: export round trip");
        let n = 16;
        let obs: Vec<f32> = batch(&mut rng, n, OBS_DIM)
            .into_iter()
            .map(|v| 0.3 * v)
            .collect();
        let w = batch(&mut rng, n, ACT_DIM);
        let s_t = Tensor::<2>::from_data(TensorData::new(obs.clone(), [n, OBS_DIM]), &dev);
        let w_t = Tensor::<2>::from_data(TensorData::new(w.clone(), [n, ACT_DIM]), &dev);
        let a = burn.forward(s_t);
        let a_burn = values(a.clone().inner());
        let grads_burn = burn.export_grads(&(a * w_t).sum().backward());

        let mut tape = ActorTape::default();
        ours.forward(&obs, &mut tape);
        let mut rows = Vec::new();
        tape.actions_rows(&mut rows);
        close(&rows, &a_burn, 1e-5, &format!("{what}: actions"));
        // ∂L/∂a = w, feature-major.
        let mut d = vec![0.0; n * ACT_DIM];
        for s in 0..n {
            for j in 0..ACT_DIM {
                d[j * n + s] = w[s * ACT_DIM + j];
            }
        }
        let mut g = ours.grads();
        ours.backward(&mut tape, &d, &mut g);
        let g = ours.export_grads(&g);
        assert_eq!(g.len(), grads_burn.len());
        for (name, (shape, v)) in &grads_burn {
            assert_eq!(&g[name].0, shape, "{name}");
            close(&g[name].1, v, 1e-4, &format!("{what}: {name}"));
        }
    }
}

/// A LayerNorm network: the forward pass equals the formula written out in
/// f64, every parameter and input gradient equals central differences, and
/// one and two threads give the same bits.
#[test]
fn layer_norm_network_matches_the_formula_and_central_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    let sizes = [5, 7, 6, 1];
    let mut mlp = Mlp::zeros(&sizes).with_layer_norm(true);
    assert!(mlp.layer_norm());
    for p in mlp.params.w.iter_mut().chain(mlp.params.b.iter_mut()) {
        p.iter_mut().for_each(|v| *v = rng.random_range(-0.8..0.8));
    }
    let n = 3;
    let x = batch(&mut rng, n, 5);
    let by_hand = |mlp: &Mlp, x: &[f32]| -> Vec<f64> {
        let w =
            |l: usize, o: usize, i: usize| f64::from(mlp.params.w[l][o * mlp.params.stride(l) + i]);
        (0..n)
            .map(|s| {
                let mut h: Vec<f64> = x[s * 5..(s + 1) * 5]
                    .iter()
                    .map(|&v| f64::from(v))
                    .collect();
                for l in 0..3 {
                    let (i, o) = (sizes[l], sizes[l + 1]);
                    let z: Vec<f64> = (0..o)
                        .map(|r| {
                            f64::from(mlp.params.b[l][r])
                                + (0..i).map(|c| w(l, r, c) * h[c]).sum::<f64>()
                        })
                        .collect();
                    h = if l < 2 {
                        let mean = z.iter().sum::<f64>() / o as f64;
                        let var = z.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / o as f64;
                        z.iter()
                            .map(|v| ((v - mean) / (var + 1e-5).sqrt()).max(0.0))
                            .collect()
                    } else {
                        z
                    };
                }
                h[0]
            })
            .collect()
    };
    let q = |mlp: &Mlp, x: &[f32]| -> f64 {
        let mut t = Tape::default();
        t.prepare(mlp, n);
        t.set_input(0, 5, x);
        mlp.forward(&mut t);
        t.output().iter().map(|&v| f64::from(v)).sum()
    };
    let mut t = Tape::default();
    t.prepare(&mlp, n);
    t.set_input(0, 5, &x);
    mlp.forward(&mut t);
    for (ours, want) in t.output().iter().zip(by_hand(&mlp, &x)) {
        assert!((f64::from(*ours) - want).abs() < 1e-5, "{ours} vs {want}");
    }
    let mut g = grads_for(&sizes);
    mlp.backward(&mut t, &[1.0; 3], Some(&mut g), Some(0..5));
    let mut gx = Vec::new();
    t.input_grad(0..5, &mut gx);
    let h = 1e-2f32;
    for k in 0..x.len() {
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[k] += h;
        xm[k] -= h;
        let fd = (q(&mlp, &xp) - q(&mlp, &xm)) / (2.0 * f64::from(h));
        assert!(
            (f64::from(gx[k]) - fd).abs() < 3e-3,
            "x[{k}]: {} vs {fd}",
            gx[k]
        );
    }
    for l in 0..3 {
        let s = mlp.params.stride(l);
        for (idx, is_w) in (0..sizes[l + 1] * sizes[l])
            .map(|k| ((k / sizes[l]) * s + k % sizes[l], true))
            .chain((0..sizes[l + 1]).map(|k| (k, false)))
        {
            let (mut p, mut m) = (mlp.clone(), mlp.clone());
            let (vp, vm) = if is_w {
                (&mut p.params.w[l][idx], &mut m.params.w[l][idx])
            } else {
                (&mut p.params.b[l][idx], &mut m.params.b[l][idx])
            };
            *vp += h;
            *vm -= h;
            let fd = (q(&p, &x) - q(&m, &x)) / (2.0 * f64::from(h));
            let ours = if is_w { g.w[l][idx] } else { g.b[l][idx] };
            assert!(
                (f64::from(ours) - fd).abs() < 3e-3,
                "layer {l} {} {idx}: {ours} vs {fd}",
                if is_w { "weight" } else { "bias" }
            );
        }
    }
    // Thread invariance at a critic's width.
    let wide = [39, 64, 64, 1];
    let mut net = Mlp::zeros(&wide).with_layer_norm(true);
    for p in net.params.w.iter_mut().chain(net.params.b.iter_mut()) {
        p.iter_mut().for_each(|v| *v = rng.random_range(-0.3..0.3));
    }
    let n = 64;
    let x = batch(&mut rng, n, 39);
    let dout = batch(&mut rng, n, 1);
    let run = |threads: usize| {
        let mut t = Tape::default();
        t.set_threads(threads);
        t.prepare(&net, n);
        t.set_input(0, 39, &x);
        net.forward(&mut t);
        let q = t.output().to_vec();
        let mut g = grads_for(&wide);
        net.backward(&mut t, &dout, Some(&mut g), Some(27..39));
        let mut da = Vec::new();
        t.input_grad(27..39, &mut da);
        (q, g, da)
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    assert!(
        run(1) == pool.install(|| run(2)),
        "one and two threads differ"
    );
}

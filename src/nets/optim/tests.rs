//! Tests of `nets::optim`.
use super::*;
use crate::nets::module::{Param, join};

/// A module holding named parameters.
struct Bag<T> {
    names: Vec<&'static str>,
    params: Vec<Param<T>>,
}
impl<T: Real> Bag<T> {
    fn new(items: &[(&'static str, Vec<f64>)]) -> Self {
        Bag {
            names: items.iter().map(|i| i.0).collect(),
            params: items.iter().map(|(_, v)| Param::new(Tensor::from_fn(&[v.len()], |i| T::from_f64(v[i])))).collect(),
        }
    }
    fn get(&self, name: &str) -> Vec<f64> {
        let i = self.names.iter().position(|n| *n == name).unwrap();
        self.params[i].value.data().iter().map(|v| v.to_f64()).collect()
    }
    fn grads(&self, gs: &[(&str, Vec<f64>)]) -> Grads<T> {
        let mut out = Grads::default();
        for (name, g) in gs {
            let i = self.names.iter().position(|n| n == name).unwrap();
            out.set_param(&self.params[i], Tensor::from_fn(&[g.len()], |k| T::from_f64(g[k])));
        }
        out
    }
}
impl<T: Real> Module<T> for Bag<T> {
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param<T>)) {
        self.names.iter().zip(&self.params).for_each(|(n, p)| f(&join(prefix, n), p));
    }
    fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param<T>)) {
        self.names.iter().zip(&mut self.params).for_each(|(n, p)| f(&join(prefix, n), p));
    }
}

/// loss = ‖A·w − b‖² with A 3×3 well conditioned, b = A·w*; ∇ = 2·Aᵀ(A·w − b).
fn quad_grad(w: &[f64]) -> (f64, Vec<f64>) {
    const A: [[f64; 3]; 3] = [[3.0, 0.5, 0.0], [0.5, 2.0, 0.3], [0.0, 0.3, 1.0]];
    const W_STAR: [f64; 3] = [1.0, -2.0, 0.5];
    let r: Vec<f64> = (0..3).map(|i| (0..3).map(|j| A[i][j] * (w[j] - W_STAR[j])).sum()).collect();
    let g = (0..3).map(|j| 2.0 * (0..3).map(|i| A[i][j] * r[i]).sum::<f64>()).collect();
    (r.iter().map(|v| v * v).sum(), g)
}

fn minimize(kind: OptimKind, group: ParamGroup, steps: usize) -> Vec<f64> {
    let mut m = Bag::<f64>::new(&[("w", vec![0.0; 3])]);
    let mut opt = Optimizer::new(kind, group).unwrap();
    for k in 0..steps {
        let (_, g) = quad_grad(&m.get("w"));
        let grads = m.grads(&[("w", g)]);
        opt.step(&mut m, &grads).unwrap();
        if k % 500 == 499 {
            let lr = opt.lr("default").unwrap();
            opt.set_lr_all(lr * 0.3).unwrap();
        }
    }
    m.get("w")
}

#[test]
fn adam_adamw_sgd_minimize_a_convex_quadratic() {
    let dist = |w: &[f64]| w.iter().zip([1.0, -2.0, 0.5]).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
    let w = minimize(OptimKind::adam(), ParamGroup::new("default", 0.05), 3000);
    assert!(dist(&w) < 1e-4 && quad_grad(&w).0 < 1e-8, "adam {w:?}");
    let w = minimize(OptimKind::adamw(), ParamGroup::new("default", 0.05).weight_decay(1e-3), 3000);
    assert!(dist(&w) < 1e-2, "adamw {w:?}");
    let w = minimize(OptimKind::sgd(0.9), ParamGroup::new("default", 0.02), 1500);
    assert!(dist(&w) < 1e-6, "sgd momentum {w:?}");
    let w = minimize(OptimKind::nesterov(0.9), ParamGroup::new("default", 0.02), 1500);
    assert!(dist(&w) < 1e-6, "nesterov {w:?}");
    let w = minimize(OptimKind::sgd(0.0), ParamGroup::new("default", 0.05), 1500);
    assert!(dist(&w) < 1e-6, "plain sgd {w:?}");
}

#[test]
fn adam_first_steps_match_the_pytorch_formula() {
    fn run<T: Real>() -> Vec<f64> {
        let mut m = Bag::<T>::new(&[("p", vec![1.0, -2.0])]);
        let mut opt = Optimizer::new(OptimKind::adam(), ParamGroup::new("default", 0.1)).unwrap();
        for g in [vec![0.5, -1.0], vec![0.1, 0.3]] {
            let grads = m.grads(&[("p", g)]);
            opt.step(&mut m, &grads).unwrap();
        }
        assert_eq!(opt.param_steps("p"), Some(2));
        m.get("p")
    }
    // Step 1: m = 0.1·g1, v = 0.001·g1², m̂ = g1, √v̂ = |g1| → p1 = p0 − 0.1·g1/(|g1| + 1e-8).
    // Step 2: m = 0.09·g1 + 0.1·g2, v = 0.000999·g1² + 0.001·g2²,
    //         p2 = p1 − (0.1/(1 − 0.81)) · m / (√v/√(1 − 0.998001) + 1e-8).
    let expect: Vec<f64> = [(1.0, 0.5, 0.1), (-2.0, -1.0, 0.3)]
        .iter()
        .map(|&(p0, g1, g2): &(f64, f64, f64)| {
            let p1 = p0 - 0.1 * g1 / (g1.abs() + 1e-8);
            let m = 0.09 * g1 + 0.1 * g2;
            let v = 0.000999 * g1 * g1 + 0.001 * g2 * g2;
            p1 - (0.1 / 0.19) * m / (v.sqrt() / 0.001999f64.sqrt() + 1e-8)
        })
        .collect();
    for got in [run::<f64>(), run::<f32>()] {
        for (a, b) in got.iter().zip(&expect) {
            assert!((a - b).abs() < 1e-6, "{got:?} vs {expect:?}");
        }
    }
}

#[test]
fn weight_decay_is_l2_for_adam_and_decoupled_for_adamw() {
    let (lr, wd) = (0.1, 0.5);
    let step = |kind| {
        let mut m = Bag::<f64>::new(&[("p", vec![2.0, -4.0])]);
        let mut opt = Optimizer::new(kind, ParamGroup::new("default", lr).weight_decay(wd)).unwrap();
        let grads = m.grads(&[("p", vec![0.0, 0.0])]);
        opt.step(&mut m, &grads).unwrap();
        m.get("p")
    };
    // Adam: g = wd·p, first step moves by lr·sign(g).
    let adam = step(OptimKind::adam());
    assert!((adam[0] - 1.9).abs() < 1e-6 && (adam[1] + 3.9).abs() < 1e-6, "{adam:?}");
    // AdamW: p·(1 − lr·wd) and a zero Adam step.
    let adamw = step(OptimKind::adamw());
    assert!((adamw[0] - 1.9).abs() < 1e-12 && (adamw[1] + 3.8).abs() < 1e-12, "{adamw:?}");
    // SGD: L2 like Adam: p − lr·wd·p.
    let sgd = step(OptimKind::sgd(0.0));
    assert!((sgd[0] - 1.9).abs() < 1e-12 && (sgd[1] + 3.8).abs() < 1e-12, "{sgd:?}");
}

#[test]
fn groups_have_their_own_lr_and_unmatched_params_use_the_default() {
    let mut m = Bag::<f64>::new(&[
        ("actor.w", vec![0.0]),
        ("actor_x", vec![0.0]),
        ("critic.w", vec![0.0]),
        ("disc.head.w", vec![0.0]),
        ("std", vec![0.0]),
    ]);
    let mut opt = Optimizer::<f64>::new(OptimKind::sgd(0.0), ParamGroup::new("default", 1.0))
        .unwrap()
        .with_group(ParamGroup::new("actor", 0.1).prefix("actor"))
        .unwrap()
        .with_group(ParamGroup::new("head", 0.001).prefix("disc.head"))
        .unwrap()
        .with_group(ParamGroup::new("nets", 0.01).prefix("critic").prefix("disc"))
        .unwrap();
    assert_eq!(opt.group_for("actor_x"), "default");
    assert_eq!(opt.group_for("disc.head.w"), "head");
    assert_eq!(opt.group_for("disc.trunk"), "nets");
    let grads = m.grads(&[("actor.w", vec![1.0]), ("actor_x", vec![1.0]), ("critic.w", vec![1.0]), ("disc.head.w", vec![1.0])]);
    let stats = opt.step(&mut m, &grads).unwrap();
    assert_eq!(m.get("actor.w"), [-0.1]);
    assert_eq!(m.get("actor_x"), [-1.0]);
    assert_eq!(m.get("critic.w"), [-0.01]);
    assert_eq!(m.get("disc.head.w"), [-0.001]);
    assert_eq!(m.get("std"), [0.0]); // no gradient: skipped
    assert_eq!(opt.param_steps("std"), None);
    assert_eq!(stats.groups.iter().map(|g| g.num_params).collect::<Vec<_>>(), [1, 1, 1, 1]);
    opt.set_lr("actor", 0.5).unwrap();
    assert_eq!(opt.lr("actor"), Some(0.5));
    assert!(opt.set_lr("nope", 0.5).unwrap_err().to_string().contains("nope"));
    assert!(opt.set_lr("actor", f64::NAN).is_err());
    opt.set_lr_all(0.25).unwrap();
    assert!(opt.groups().iter().all(|g| g.lr == 0.25));
    let dup = Optimizer::<f64>::new(OptimKind::adam(), ParamGroup::new("a", 1.0)).unwrap().with_group(ParamGroup::new("a", 1.0));
    assert!(dup.is_err());
    assert!(Optimizer::<f64>::new(OptimKind::Sgd { momentum: 0.0, dampening: 0.0, nesterov: true }, ParamGroup::new("a", 1.0)).is_err());
}

#[test]
fn grad_clipping_scales_each_group_by_its_norm() {
    let mut m = Bag::<f64>::new(&[("a.x", vec![0.0, 0.0]), ("a.y", vec![0.0]), ("b", vec![0.0])]);
    let mut opt = Optimizer::new(OptimKind::sgd(0.0), ParamGroup::new("default", 1.0))
        .unwrap()
        .with_group(ParamGroup::new("a", 1.0).prefix("a").max_grad_norm(1.0))
        .unwrap();
    // group a: ‖(3, 4, 12)‖ = 13 → scale 1/(13 + 1e-6); default group: no clipping.
    let grads = m.grads(&[("a.x", vec![3.0, 4.0]), ("a.y", vec![12.0]), ("b", vec![7.0])]);
    let stats = opt.step(&mut m, &grads).unwrap();
    let s = 1.0 / (13.0 + 1e-6);
    assert_eq!(stats.groups[1].grad_norm, 13.0);
    assert!((stats.groups[1].clip_scale - s).abs() < 1e-15);
    assert_eq!((stats.groups[0].grad_norm, stats.groups[0].clip_scale), (7.0, 1.0));
    assert!((stats.total_grad_norm() - (169.0f64 + 49.0).sqrt()).abs() < 1e-12);
    let ax = m.get("a.x");
    assert!((ax[0] + 3.0 * s).abs() < 1e-15 && (ax[1] + 4.0 * s).abs() < 1e-15);
    assert!((m.get("a.y")[0] + 12.0 * s).abs() < 1e-15);
    assert_eq!(m.get("b"), [-7.0]);
    // below the limit nothing is scaled
    let grads = m.grads(&[("a.x", vec![0.3, 0.4])]);
    assert_eq!(opt.step(&mut m, &grads).unwrap().groups[1].clip_scale, 1.0);
}

#[test]
fn total_norm_clipping_scales_every_group_by_the_joint_norm() {
    let mut m = Bag::<f64>::new(&[("a", vec![0.0, 0.0]), ("b", vec![0.0])]);
    let mut opt = Optimizer::new(OptimKind::sgd(0.0), ParamGroup::new("default", 1.0))
        .unwrap()
        .with_group(ParamGroup::new("a", 0.5).prefix("a"))
        .unwrap()
        .with_total_grad_norm_clip(2.6)
        .unwrap();
    // joint norm ‖(3, 4, 12)‖ = 13 over both groups → every gradient × 2.6/(13 + 1e-6)
    let grads = m.grads(&[("a", vec![3.0, 4.0]), ("b", vec![12.0])]);
    let stats = opt.step(&mut m, &grads).unwrap();
    let s = 2.6 / (13.0 + 1e-6);
    assert_eq!(stats.total_grad_norm(), 13.0, "the reported norm is before clipping");
    assert!(stats.groups.iter().all(|g| (g.clip_scale - s).abs() < 1e-15));
    let a = m.get("a");
    assert!((a[0] + 0.5 * 3.0 * s).abs() < 1e-15 && (a[1] + 0.5 * 4.0 * s).abs() < 1e-15, "group lr still applies");
    assert!((m.get("b")[0] + 12.0 * s).abs() < 1e-15);
    // below the limit nothing is scaled; a bad limit is a config error
    let grads = m.grads(&[("a", vec![0.3, 0.4])]);
    assert!(opt.step(&mut m, &grads).unwrap().groups.iter().all(|g| g.clip_scale == 1.0));
    let bad = Optimizer::<f64>::new(OptimKind::adam(), ParamGroup::new("a", 1.0)).unwrap().with_total_grad_norm_clip(0.0);
    assert!(matches!(bad, Err(crate::Error::Config { .. })));
}

#[test]
fn state_round_trip_gives_identical_subsequent_steps() {
    fn grads_at(k: usize) -> Vec<(&'static str, Vec<f64>)> {
        vec![("actor.w", vec![0.3 - k as f64 * 0.1, 1.0]), ("critic.w", vec![(k as f64).sin()])]
    }
    fn check(kind: OptimKind) {
        let items = [("actor.w", vec![1.0, 2.0]), ("critic.w", vec![-1.0])];
        let build = || {
            Optimizer::<f32>::new(kind, ParamGroup::new("default", 1e-3).weight_decay(0.01))
                .unwrap()
                .with_group(ParamGroup::new("actor", 1e-2).prefix("actor").max_grad_norm(0.5))
                .unwrap()
        };
        let (mut m1, mut o1) = (Bag::<f32>::new(&items), build());
        for k in 0..3 {
            let g = m1.grads(&grads_at(k));
            o1.step(&mut m1, &g).unwrap();
        }
        o1.set_lr("actor", 0.0123).unwrap();
        let mut ck = Checkpoint::new();
        ck.insert_module("model", &m1);
        o1.save_state(&mut ck, "optim");
        let p = std::env::temp_dir().join(format!("legged_rl_optim_{}_{:?}.safetensors", std::process::id(), o1.kind_name()));
        ck.save(&p).unwrap();
        let ck = Checkpoint::load(&p).unwrap();
        let (mut m2, mut o2) = (Bag::<f32>::new(&[("actor.w", vec![0.0; 2]), ("critic.w", vec![0.0])]), build());
        ck.load_module("model", &mut m2).unwrap();
        o2.load_state(&ck, "optim").unwrap();
        assert_eq!(o2.lr("actor"), Some(0.0123));
        assert_eq!(o2.param_steps("actor.w"), Some(3));
        for k in 3..6 {
            let (g1, g2) = (m1.grads(&grads_at(k)), m2.grads(&grads_at(k)));
            o1.step(&mut m1, &g1).unwrap();
            o2.step(&mut m2, &g2).unwrap();
        }
        for n in ["actor.w", "critic.w"] {
            assert_eq!(m1.get(n), m2.get(n), "{n}");
        }
    }
    check(OptimKind::adam());
    check(OptimKind::adamw());
    check(OptimKind::sgd(0.9));
}

#[test]
fn load_state_reports_mismatches_and_changes_nothing() {
    let mut m = Bag::<f32>::new(&[("w", vec![1.0, 2.0])]);
    let mut adam = Optimizer::<f32>::new(OptimKind::adam(), ParamGroup::new("default", 1e-3)).unwrap();
    let g = m.grads(&[("w", vec![0.1, 0.2])]);
    adam.step(&mut m, &g).unwrap();
    let mut ck = Checkpoint::new();
    adam.save_state(&mut ck, "optim");
    // SGD cannot read Adam moments; an f64 Adam cannot read f32 moments.
    let mut sgd = Optimizer::<f32>::new(OptimKind::sgd(0.9), ParamGroup::new("default", 0.5)).unwrap();
    let msg = sgd.load_state(&ck, "optim").unwrap_err().to_string();
    assert!(msg.contains("optim.state.w.exp_avg`") && msg.contains("optim.state.w.exp_avg_sq"), "{msg}");
    assert_eq!(sgd.lr("default"), Some(0.5));
    let mut adam64 = Optimizer::<f64>::new(OptimKind::adam(), ParamGroup::new("default", 0.5)).unwrap();
    let msg = adam64.load_state(&ck, "optim").unwrap_err().to_string();
    assert!(msg.contains("dtype F32"), "{msg}");
    // another group layout: missing lr of `actor`, unknown group `default` is fine (exists)
    let mut grouped = Optimizer::<f32>::new(OptimKind::adam(), ParamGroup::new("default", 0.5))
        .unwrap()
        .with_group(ParamGroup::new("actor", 0.5).prefix("actor"))
        .unwrap();
    let msg = grouped.load_state(&ck, "optim").unwrap_err().to_string();
    assert!(msg.contains("missing tensor `optim.lr.actor`"), "{msg}");
    assert_eq!(grouped.param_steps("w"), None);
}

#[test]
fn non_finite_gradient_names_the_param_and_changes_nothing() {
    let mut m = Bag::<f32>::new(&[("a", vec![1.0]), ("b", vec![2.0, 3.0]), ("c", vec![4.0])]);
    let mut opt = Optimizer::<f32>::new(OptimKind::adam(), ParamGroup::new("default", 0.1)).unwrap();
    let g = m.grads(&[("a", vec![1.0]), ("b", vec![1.0, 1.0]), ("c", vec![1.0])]);
    opt.step(&mut m, &g).unwrap();
    let before: Vec<Vec<f64>> = ["a", "b", "c"].iter().map(|n| m.get(n)).collect();
    let g = m.grads(&[("a", vec![1.0]), ("b", vec![1.0, f64::NAN]), ("c", vec![f64::INFINITY])]);
    let err = opt.step(&mut m, &g).unwrap_err();
    assert!(matches!(&err, Error::NonFinite { origin } if origin == "gradient of `b`"), "{err}");
    let after: Vec<Vec<f64>> = ["a", "b", "c"].iter().map(|n| m.get(n)).collect();
    assert_eq!(before, after);
    assert_eq!(opt.param_steps("a"), Some(1));
    // a wrongly shaped gradient is an error too
    let mut g = Grads::default();
    g.set_param(&m.params[0], Tensor::zeros(&[2]));
    assert!(opt.step(&mut m, &g).unwrap_err().to_string().contains("`a`"));
}

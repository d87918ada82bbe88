//! Gradient checks of every op in f64 against central finite differences, plus the tape's
//! own guarantees (fan-out accumulation, repeatable backward, second order).

use crate::nets::gradcheck::{check, sample};
use crate::nets::ops::{BinaryKind, UnaryKind};
use crate::nets::{Tape, Tensor, Var};

fn ok(r: std::result::Result<(), String>) {
    if let Err(e) = r {
        panic!("{e}");
    }
}

fn positive(shape: &[usize], seed: u64) -> Tensor<f64> {
    sample(shape, seed).map(|v| v.abs() + 0.5)
}

#[test]
fn unary_ops_gradcheck() {
    let kinds = [
        UnaryKind::Neg,
        UnaryKind::Exp,
        UnaryKind::Abs,
        UnaryKind::Square,
        UnaryKind::Tanh,
        UnaryKind::Sigmoid,
        UnaryKind::Relu,
        UnaryKind::Elu(1.0),
        UnaryKind::Elu(0.7),
        UnaryKind::LeakyRelu(0.1),
        UnaryKind::Softplus,
        UnaryKind::Mish,
        UnaryKind::Pow(3.0),
        UnaryKind::AddScalar(0.3),
        UnaryKind::MulScalar(-1.7),
        UnaryKind::Huber(0.4),
    ];
    for k in kinds {
        let x = sample(&[3, 5], 1).map(|v| v * 3.0);
        ok(check(&[x], |t, v| Ok(t.unary(k, v[0]))).map_err(|e| format!("{k:?}: {e}")));
    }
    for k in [UnaryKind::Log, UnaryKind::Sqrt, UnaryKind::Recip, UnaryKind::Pow(1.5)] {
        ok(check(&[positive(&[4, 3], 2)], |t, v| Ok(t.unary(k, v[0]))).map_err(|e| format!("{k:?}: {e}")));
    }
}

#[test]
fn binary_ops_gradcheck_with_broadcasting() {
    let shapes: [(&[usize], &[usize]); 5] = [(&[3, 4], &[3, 4]), (&[3, 4], &[1, 4]), (&[3, 4], &[4]), (&[3, 4], &[1]), (&[3, 1], &[1, 4])];
    for kind in [BinaryKind::Add, BinaryKind::Sub, BinaryKind::Mul, BinaryKind::Div, BinaryKind::Min, BinaryKind::Max] {
        for (sa, sb) in shapes {
            let a = sample(sa, 3);
            let b = if kind == BinaryKind::Div { positive(sb, 4) } else { sample(sb, 4) };
            ok(check(&[a.clone(), b.clone()], |t, v| t.binary(kind, v[0], v[1])).map_err(|e| format!("{kind:?} {sa:?} {sb:?}: {e}")));
            // and with the broadcast operand first
            if kind != BinaryKind::Div {
                ok(check(&[b, a], |t, v| t.binary(kind, v[0], v[1])).map_err(|e| format!("{kind:?} {sb:?} {sa:?}: {e}")));
            }
        }
    }
}

#[test]
fn matmul_and_linear_gradcheck() {
    for (ta, tb) in [(false, false), (true, false), (false, true), (true, true)] {
        let a = if ta { sample(&[4, 3], 5) } else { sample(&[3, 4], 5) };
        let b = if tb { sample(&[2, 4], 6) } else { sample(&[4, 2], 6) };
        ok(check(&[a, b], |t, v| t.matmul_t(v[0], ta, v[1], tb)).map_err(|e| format!("ta {ta} tb {tb}: {e}")));
    }
    // 3-D input folded into rows
    ok(check(&[sample(&[2, 3, 4], 7), sample(&[4, 5], 8)], |t, v| t.matmul(v[0], v[1])));
    ok(check(&[sample(&[5, 4], 9), sample(&[3, 4], 10), sample(&[3], 11)], |t, v| t.linear(v[0], v[1], Some(v[2]))));
    ok(check(&[sample(&[2, 2, 4], 9), sample(&[3, 4], 10)], |t, v| t.linear(v[0], v[1], None)));
    // batch-1 (matrix–vector path)
    ok(check(&[sample(&[1, 6], 12), sample(&[5, 6], 13), sample(&[5], 14)], |t, v| t.linear(v[0], v[1], Some(v[2]))));
}

#[test]
fn clamp_select_and_reductions_gradcheck() {
    ok(check(&[sample(&[4, 5], 15)], |t, v| Ok(t.clamp(v[0], -0.5, 0.4))));
    let mask: Vec<bool> = (0..12).map(|i| i % 3 == 0).collect();
    ok(check(&[sample(&[3, 4], 16), sample(&[3, 4], 17)], |t, v| t.select(&mask, v[0], v[1])));
    ok(check(&[sample(&[3, 4], 18)], |t, v| Ok(t.sum(v[0]))));
    ok(check(&[sample(&[3, 4], 19)], |t, v| Ok(t.mean(v[0]))));
    for axis in 0..3 {
        for keep in [false, true] {
            ok(check(&[sample(&[2, 3, 4], 20)], |t, v| t.sum_axis(v[0], axis, keep)).map_err(|e| format!("sum axis {axis}: {e}")));
            ok(check(&[sample(&[2, 3, 4], 21)], |t, v| t.mean_axis(v[0], axis, keep)).map_err(|e| format!("mean axis {axis}: {e}")));
        }
    }
    ok(check(&[sample(&[1, 4], 22)], |t, v| t.broadcast_to(v[0], &[3, 4])));
    ok(check(&[sample(&[3, 4], 23)], |t, v| t.sum_to(v[0], &[3, 1])));
}

#[test]
fn softmax_family_and_norms_gradcheck() {
    ok(check(&[sample(&[3, 5], 24).map(|v| v * 3.0)], |t, v| Ok(t.softmax(v[0]))));
    ok(check(&[sample(&[3, 5], 25).map(|v| v * 3.0)], |t, v| Ok(t.log_softmax(v[0]))));
    ok(check(&[sample(&[2, 12], 26)], |t, v| t.simnorm(v[0], 4)));
    ok(check(&[sample(&[4, 6], 27), sample(&[6], 28), sample(&[6], 29)], |t, v| t.layer_norm(v[0], v[1], v[2], 1e-5)));
}

#[test]
fn shape_ops_gradcheck() {
    ok(check(&[sample(&[2, 6], 30)], |t, v| t.reshape(v[0], &[3, 4])));
    ok(check(&[sample(&[2, 5], 31)], |t, v| t.transpose(v[0])));
    for axis in 0..2 {
        ok(check(&[sample(&[2, 3], 32), sample(&[2, 3], 33)], |t, v| t.concat(&[v[0], v[1], v[0]], axis)));
        ok(check(&[sample(&[4, 5], 34)], |t, v| t.slice(v[0], axis, 1, 3)));
    }
    ok(check(&[sample(&[4, 3], 35)], |t, v| t.index_rows(v[0], &[3, 0, 3, 1])));
    ok(check(&[sample(&[4, 3], 36)], |t, v| t.gather_cols(v[0], &[2, 0, 1, 2])));
}

#[test]
fn losses_gradcheck() {
    ok(check(&[sample(&[4, 3], 37), sample(&[4, 3], 38)], |t, v| t.mse(v[0], v[1])));
    ok(check(&[sample(&[4, 3], 39), sample(&[4, 3], 40)], |t, v| t.huber(v[0], v[1], 0.3)));
    ok(check(&[sample(&[4, 5], 41).map(|v| 2.0 * v)], |t, v| t.cross_entropy(v[0], &[1, 4, 0, 2])));
    let probs = {
        let mut tape = Tape::<f64>::new();
        let l = tape.constant(sample(&[4, 5], 42));
        let s = tape.softmax(l);
        tape.value(s).clone()
    };
    ok(check(&[sample(&[4, 5], 43), probs], |t, v| t.soft_cross_entropy(v[0], v[1])));
}

#[test]
fn conv_and_pool_gradcheck() {
    // stride 1 / padding 1, and stride 2 / no padding, non-square kernels and images
    ok(check(&[sample(&[2, 2, 5, 4], 44), sample(&[3, 2, 3, 3], 45), sample(&[3], 46)], |t, v| {
        t.conv2d(v[0], v[1], Some(v[2]), (1, 1), (1, 1))
    }));
    ok(check(&[sample(&[1, 2, 6, 7], 47), sample(&[2, 2, 3, 2], 48)], |t, v| t.conv2d(v[0], v[1], None, (2, 2), (0, 1))));
    ok(check(&[sample(&[2, 3, 7], 49), sample(&[4, 3, 3], 50), sample(&[4], 51)], |t, v| t.conv1d(v[0], v[1], Some(v[2]), 2, 1)));
    ok(check(&[sample(&[2, 2, 4, 6], 52)], |t, v| t.max_pool2d(v[0], 2, 2)));
    ok(check(&[sample(&[1, 2, 5, 5], 53)], |t, v| t.avg_pool2d(v[0], 3, 2)));
}

#[test]
fn dropout_scales_kept_values_and_gradcheck_with_fixed_mask() {
    use rand::SeedableRng;
    let mut tape = Tape::<f64>::new();
    let x = tape.leaf(Tensor::ones(&[100, 10]));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let y = tape.dropout(x, 0.25, &mut rng).unwrap();
    let vals = tape.value(y).data();
    let zeros = vals.iter().filter(|&&v| v == 0.0).count();
    assert!((150..350).contains(&zeros), "{zeros} of 1000 dropped at p = 0.25");
    assert!(vals.iter().all(|&v| v == 0.0 || (v - 1.0 / 0.75).abs() < 1e-12));
    // the mask is drawn once per call; re-seeding inside `f` keeps it fixed across evaluations
    ok(check(&[sample(&[4, 5], 54)], |t, v| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        t.dropout(v[0], 0.5, &mut rng)
    }));
}

#[test]
fn fan_out_accumulates() {
    // y = x·x + 5x + 4  →  dy/dx = 2x + 5
    let mut tape = Tape::<f64>::new();
    let x = tape.leaf(Tensor::new(&[3], vec![-1.0, 0.5, 2.0]).unwrap());
    let xx = tape.mul(x, x).unwrap();
    let fx = tape.mul_scalar(x, 5.0);
    let s = tape.add(xx, fx).unwrap();
    let y = tape.add_scalar(s, 4.0);
    let l = tape.sum(y);
    let g = tape.backward(l).unwrap();
    assert_eq!(g.leaf_index(x.index()).unwrap().data(), &[3.0, 6.0, 9.0]);
}

#[test]
fn backward_twice_is_identical_and_zero_seed_gives_zero() {
    let mut tape = Tape::<f64>::new();
    let x = tape.leaf(sample(&[4, 3], 55));
    let w = tape.leaf(sample(&[2, 3], 56));
    let h = tape.linear(x, w, None).unwrap();
    let h = tape.tanh(h);
    let l = tape.sum(h);
    let g1 = tape.backward(l).unwrap();
    let g2 = tape.backward(l).unwrap();
    assert_eq!(g1.leaf_index(w.index()), g2.leaf_index(w.index()));
    let z = tape.backward_with(h, Tensor::zeros(&[4, 2])).unwrap();
    assert!(z.leaf_index(w.index()).unwrap().data().iter().all(|&v| v == 0.0));
    assert!(z.leaf_index(x.index()).unwrap().data().iter().all(|&v| v == 0.0));
}

#[test]
fn constants_get_no_gradient_and_bad_loss_is_an_error() {
    let mut tape = Tape::<f64>::new();
    let c = tape.constant(sample(&[2, 2], 57));
    let x = tape.leaf(sample(&[2, 2], 58));
    let p = tape.mul(c, x).unwrap();
    assert!(tape.backward(p).is_err(), "a loss with 4 elements must be rejected");
    let l = tape.sum(p);
    let g = tape.backward(l).unwrap();
    assert!(g.leaf_index(c.index()).is_none());
    assert_eq!(g.leaf_index(x.index()).unwrap(), tape.value(c));
}

/// The discriminator used by the gradient-penalty tests: a two-layer MLP on `x`.
fn disc(t: &mut Tape<f64>, x: Var, w1: Var, b1: Var, w2: Var, b2: Var, act: UnaryKind<f64>) -> crate::Result<Var> {
    let h = t.linear(x, w1, Some(b1))?;
    let h = t.unary(act, h);
    t.linear(h, w2, Some(b2))
}

#[test]
fn gradient_penalty_second_order_gradcheck() {
    // gp = Σ ‖∇ₓ Σ D(x)‖²; its gradient with respect to D's weights needs the recorded
    // backward. `check` differentiates gp numerically, i.e. by finite differences of the
    // first-order gradient computed with grad_graph.
    for act in [UnaryKind::Tanh, UnaryKind::Elu(1.0), UnaryKind::Sigmoid, UnaryKind::Mish, UnaryKind::Softplus, UnaryKind::LeakyRelu(0.2)] {
        let inputs = [sample(&[3, 4], 60), sample(&[5, 4], 61), sample(&[5], 62), sample(&[1, 5], 63), sample(&[1], 64)];
        ok(check(&inputs, |t, v| {
            let d = disc(t, v[0], v[1], v[2], v[3], v[4], act)?;
            let s = t.sum(d);
            let gx = t.grad_graph(s, &[v[0]])?[0];
            let sq = t.square(gx);
            let per_row = t.sum_axis(sq, 1, false)?;
            Ok(t.mean(per_row))
        })
        .map_err(|e| format!("{act:?}: {e}")));
    }
}

#[test]
fn grad_graph_first_order_matches_backward() {
    let mut tape = Tape::<f64>::new();
    let x = tape.leaf(sample(&[3, 4], 65));
    let w = tape.leaf(sample(&[2, 4], 66));
    let h = tape.linear(x, w, None).unwrap();
    let h = tape.softmax(h);
    let l = tape.log(h);
    let l = tape.sum(l);
    let g = tape.backward(l).unwrap();
    let gg = tape.grad_graph(l, &[x, w]).unwrap();
    assert!(tape.value(gg[0]).max_abs_diff(g.leaf_index(x.index()).unwrap()).unwrap() < 1e-12);
    assert!(tape.value(gg[1]).max_abs_diff(g.leaf_index(w.index()).unwrap()).unwrap() < 1e-12);
}

#[test]
fn grad_graph_through_conv_is_a_clear_error() {
    let mut tape = Tape::<f64>::new();
    let x = tape.leaf(sample(&[1, 1, 4, 4], 67));
    let w = tape.leaf(sample(&[1, 1, 3, 3], 68));
    let y = tape.conv2d(x, w, None, (1, 1), (0, 0)).unwrap();
    let s = tape.sum(y);
    let e = tape.grad_graph(s, &[x]).unwrap_err().to_string();
    assert!(e.contains("conv2d"), "{e}");
}

#[test]
fn shape_errors_name_both_shapes() {
    let mut tape = Tape::<f32>::new();
    let a = tape.constant(Tensor::zeros(&[2, 3]));
    let b = tape.constant(Tensor::zeros(&[4, 3]));
    let e = tape.add(a, b).unwrap_err().to_string();
    assert!(e.contains("[2, 3]") && e.contains("[4, 3]"), "{e}");
    let e = tape.matmul(a, b).unwrap_err().to_string();
    assert!(e.contains("[2, 3]") && e.contains("[4, 3]"), "{e}");
}

#[test]
fn gradcheck_catches_a_missing_gradient() {
    // f reads the leaf's value into a constant: the numeric gradient is 2x, the analytic 0.
    let r = check(&[sample(&[2, 2], 69)], |t, v| {
        let c = t.value(v[0]).clone();
        let c = t.constant(c);
        t.mul(c, c)
    });
    assert!(r.is_err());
}

#[test]
fn conv2d_matches_the_direct_sum() {
    // batch > 1, strides, asymmetric padding, several channels: against the definition
    for (xs, ws, stride, pad) in [
        ([3, 2, 7, 9], [4, 2, 3, 2], (2, 1), (1, 0)),
        ([2, 1, 8, 6], [3, 1, 5, 5], (2, 2), (0, 2)),
        ([1, 3, 4, 4], [2, 3, 1, 1], (1, 1), (0, 0)),
    ] {
        let mut tape = Tape::<f64>::new();
        let (x, w, b) = (sample(&xs, 7), sample(&ws, 8), sample(&[ws[0]], 9));
        let (xv, wv, bv) = (tape.constant(x.clone()), tape.constant(w.clone()), tape.constant(b.clone()));
        let y = tape.conv2d(xv, wv, Some(bv), stride, pad).unwrap();
        let ys = tape.shape(y).to_vec();
        let (oh, ow) = ((xs[2] + 2 * pad.0 - ws[2]) / stride.0 + 1, (xs[3] + 2 * pad.1 - ws[3]) / stride.1 + 1);
        assert_eq!(ys, vec![xs[0], ws[0], oh, ow]);
        for n in 0..xs[0] {
            for o in 0..ws[0] {
                for oy in 0..oh {
                    for ox in 0..ow {
                        let mut want = b.data()[o];
                        for c in 0..xs[1] {
                            for i in 0..ws[2] {
                                for j in 0..ws[3] {
                                    let (yy, xx) =
                                        ((oy * stride.0 + i) as isize - pad.0 as isize, (ox * stride.1 + j) as isize - pad.1 as isize);
                                    if yy < 0 || xx < 0 || yy as usize >= xs[2] || xx as usize >= xs[3] {
                                        continue;
                                    }
                                    let xi = ((n * xs[1] + c) * xs[2] + yy as usize) * xs[3] + xx as usize;
                                    want += x.data()[xi] * w.data()[((o * ws[1] + c) * ws[2] + i) * ws[3] + j];
                                }
                            }
                        }
                        let got = tape.value(y).data()[((n * ws[0] + o) * oh + oy) * ow + ox];
                        assert!((got - want).abs() < 1e-12, "{xs:?} {ws:?}: y[{n},{o},{oy},{ox}] = {got}, want {want}");
                    }
                }
            }
        }
    }
}

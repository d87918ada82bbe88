//! Tests of the recurrent layers.

use super::*;
use crate::nets::gradcheck::{check_module, sample};
use crate::nets::{Linear, OptimKind, Optimizer, ParamGroup, Tensor};
use rand::{Rng, SeedableRng};

fn rnn<T: Real>(kind: RnnKind, input: usize, hidden: usize, layers: usize, seed: u64) -> Rnn<T> {
    Rnn::with_layers(kind, input, hidden, layers, &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed)).unwrap()
}

/// `[T, B]` mask with the given `(t, b)` entries set.
fn mask(steps: usize, b: usize, set: &[(usize, usize)]) -> Vec<bool> {
    let mut m = vec![false; steps * b];
    set.iter().for_each(|&(t, r)| m[t * b + r] = true);
    m
}

/// Outputs and final state flattened into one vector, so one check covers both.
fn seq_all(tape: &mut Tape<f64>, m: &Rnn<f64>, v: &[Var], resets: Option<&[bool]>, valid: Option<&[bool]>) -> Result<Var> {
    let (out, fin) = m.forward_seq(tape, v[0], v[1], resets, valid)?;
    let n_out = tape.value(out).len();
    let n_fin = tape.value(fin).len();
    let a = tape.reshape(out, &[n_out])?;
    let b = tape.reshape(fin, &[n_fin])?;
    tape.concat(&[a, b], 0)
}

#[test]
fn gradcheck_six_steps_with_reset_and_padding() {
    let (steps, b) = (6, 3);
    let resets = mask(steps, b, &[(3, 1)]);
    // row 2 is a padded trajectory of length 4
    let valid: Vec<bool> = (0..steps * b).map(|i| !(i % b == 2 && i / b >= 4)).collect();
    for (kind, layers) in [(RnnKind::Lstm, 1), (RnnKind::Gru, 1), (RnnKind::Lstm, 2), (RnnKind::Gru, 2)] {
        let m = rnn::<f64>(kind, 3, 4, layers, 11);
        let x = sample(&[steps, b, 3], 1);
        let h0 = sample(&[b, m.state_size()], 2);
        check_module(&m, &[x.clone(), h0.clone()], |t, m, v| seq_all(t, m, v, Some(&resets), None))
            .unwrap_or_else(|e| panic!("{kind:?} x{layers}, resets: {e}"));
        if layers == 1 {
            check_module(&m, &[x, h0], |t, m, v| seq_all(t, m, v, Some(&resets), Some(&valid)))
                .unwrap_or_else(|e| panic!("{kind:?}, resets + valid: {e}"));
        }
    }
}

#[test]
fn gradcheck_tape_step() {
    for kind in [RnnKind::Lstm, RnnKind::Gru] {
        let m = rnn::<f64>(kind, 3, 4, 2, 12);
        let (x, h0) = (sample(&[2, 3], 3), sample(&[2, m.state_size()], 4));
        check_module(&m, &[x, h0], |t, m, v| {
            let (_, s1) = m.step(t, v[0], v[1])?;
            let (_, s2) = m.step(t, v[0], s1)?;
            Ok(s2)
        })
        .unwrap_or_else(|e| panic!("{kind:?}: {e}"));
    }
}

#[test]
fn reset_cuts_the_dependence_on_earlier_steps() {
    let (steps, b, reset_at) = (6, 3, 3);
    let resets = mask(steps, b, &[(reset_at, 1)]);
    for kind in [RnnKind::Lstm, RnnKind::Gru] {
        let m = rnn::<f64>(kind, 3, 4, 1, 13);
        // d Σ out[t ≥ reset_at, row, :] / d inputs
        let grads_for_row = |row: usize| {
            let mut tape = Tape::new();
            let x = tape.leaf(sample(&[steps, b, 3], 5));
            let h0 = tape.leaf(sample(&[b, m.state_size()], 6));
            let (out, _) = m.forward_seq(&mut tape, x, h0, Some(&resets), None).unwrap();
            let seed = Tensor::from_fn(&[steps, b, 4], |i| if i / (b * 4) >= reset_at && (i / 4) % b == row { 1.0 } else { 0.0 });
            let g = tape.backward_with(out, seed).unwrap();
            (
                g.leaf_index(x.index()).unwrap().clone(),
                g.leaf_index(h0.index()).cloned().unwrap_or_else(|| Tensor::zeros(&[b, m.state_size()])),
            )
        };
        let at = |g: &Tensor<f64>, t: usize, r: usize| g.data()[(t * b + r) * 3..(t * b + r + 1) * 3].to_vec();
        let (gx, gh) = grads_for_row(1);
        for t in 0..reset_at {
            assert!(at(&gx, t, 1).iter().all(|&v| v == 0.0), "{kind:?}: step {t} leaks through the reset: {:?}", at(&gx, t, 1));
        }
        assert!(gh.row(1).iter().all(|&v| v == 0.0), "{kind:?}: initial state leaks through the reset");
        assert!(at(&gx, reset_at, 1).iter().any(|&v| v.abs() > 1e-6), "{kind:?}: no gradient after the reset");
        let (gx, gh) = grads_for_row(0);
        for t in 0..reset_at {
            assert!(at(&gx, t, 0).iter().any(|&v| v.abs() > 1e-6), "{kind:?}: row without reset lost its gradient at step {t}");
        }
        assert!(gh.row(0).iter().any(|&v| v.abs() > 1e-6));
    }
}

#[test]
fn padded_steps_output_zero_and_keep_the_state() {
    let (steps, b) = (6, 3);
    let valid: Vec<bool> = (0..steps * b).map(|i| !(i % b == 2 && i / b >= 4)).collect();
    for kind in [RnnKind::Lstm, RnnKind::Gru] {
        let m = rnn::<f64>(kind, 3, 4, 2, 14);
        let x = sample(&[steps, b, 3], 7);
        let h0 = sample(&[b, m.state_size()], 8);
        let mut tape = Tape::new();
        let (xv, hv) = (tape.constant(x.clone()), tape.constant(h0.clone()));
        let (out, fin) = m.forward_seq(&mut tape, xv, hv, None, Some(&valid)).unwrap();
        for t in 4..steps {
            let o = &tape.value(out).data()[(t * b + 2) * 4..(t * b + 3) * 4];
            assert!(o.iter().all(|&v| v == 0.0), "{kind:?}: padded output at step {t}: {o:?}");
        }
        // the same row run for its 4 valid steps only
        let x4 = tape.constant(Tensor::new(&[4, b, 3], x.data()[..4 * b * 3].to_vec()).unwrap());
        let (_, fin4) = m.forward_seq(&mut tape, x4, hv, None, None).unwrap();
        assert_eq!(tape.value(fin).row(2), tape.value(fin4).row(2), "{kind:?}");
        assert_ne!(tape.value(fin).row(0), tape.value(fin4).row(0));
    }
}

#[test]
fn infer_step_equals_tape_with_resets() {
    for (kind, layers, rows) in [(RnnKind::Lstm, 1, 1), (RnnKind::Gru, 1, 1), (RnnKind::Lstm, 2, 5), (RnnKind::Gru, 2, 5)] {
        let m = rnn::<f32>(kind, 6, 8, layers, 15);
        let steps = 5;
        let x: Tensor<f32> = sample(&[steps, rows, 6], 9).cast();
        let h0: Tensor<f32> = sample(&[rows, m.state_size()], 10).cast();
        let resets = mask(steps, rows, &[(2, rows - 1), (4, 0)]);
        let mut tape = Tape::new();
        let (xv, hv) = (tape.constant(x.clone()), tape.constant(h0.clone()));
        let (out, fin) = m.forward_seq(&mut tape, xv, hv, Some(&resets), None).unwrap();
        // the first step, through `step`
        let x0 = tape.constant(Tensor::new(&[rows, 6], x.data()[..rows * 6].to_vec()).unwrap());
        let (y0, _) = m.step(&mut tape, x0, hv).unwrap();

        let mut state = h0.data().to_vec();
        let mut scratch = RnnScratch::default();
        for t in 0..steps {
            m.reset_rows(&mut state, &resets[t * rows..(t + 1) * rows]).unwrap();
            let y = m.infer_step(&x.data()[t * rows * 6..(t + 1) * rows * 6], rows, &mut state, &mut scratch).unwrap();
            let want = &tape.value(out).data()[t * rows * 8..(t + 1) * rows * 8];
            let diff = y.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(diff < 1e-5, "{kind:?} x{layers}, rows {rows}, step {t}: {diff}");
            if t == 0 {
                assert!(y.iter().zip(tape.value(y0).data()).all(|(a, b)| (a - b).abs() < 1e-5));
            }
        }
        let diff = state.iter().zip(tape.value(fin).data()).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(diff < 1e-5, "{kind:?} final state: {diff}");
    }
}

#[test]
fn reset_rows_zeroes_only_marked_rows_and_shapes_are_checked() {
    let m = rnn::<f32>(RnnKind::Lstm, 2, 3, 1, 16);
    let mut state = vec![1.0f32; 3 * 6];
    m.reset_rows(&mut state, &[false, true, false]).unwrap();
    assert!(state[..6].iter().chain(&state[12..]).all(|&v| v == 1.0) && state[6..12].iter().all(|&v| v == 0.0));
    assert!(m.reset_rows(&mut state, &[true]).is_err());
    // one env (rsl_rl PR #35 broke on num_envs = 1)
    let mut one = vec![1.0f32; 6];
    m.reset_rows(&mut one, &[true]).unwrap();
    assert!(one.iter().all(|&v| v == 0.0));
    let mut scratch = RnnScratch::default();
    assert!(m.infer_step(&[0.0; 3], 1, &mut one, &mut scratch).is_err());
    assert!(m.infer_step(&[0.0; 2], 1, &mut [0.0; 5], &mut scratch).is_err());
    let mut tape = Tape::new();
    let x = tape.constant(Tensor::zeros(&[2, 2]));
    let bad = tape.constant(Tensor::zeros(&[2, 5]));
    assert!(m.step(&mut tape, x, bad).is_err());
    assert!(Rnn::<f32>::new(RnnKind::Gru, 0, 3, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0)).is_err());
}

#[test]
fn parameter_names_shapes_and_init_follow_pytorch() {
    let m = rnn::<f64>(RnnKind::Lstm, 5, 8, 2, 17);
    let named = m.named_tensors();
    let names: Vec<&str> = named.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        ["weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0", "weight_ih_l1", "weight_hh_l1", "bias_ih_l1", "bias_hh_l1"]
    );
    let shapes: Vec<&[usize]> = named.iter().map(|(_, t)| t.shape()).collect();
    assert_eq!(shapes, [&[32, 5][..], &[32, 8], &[32], &[32], &[32, 8], &[32, 8], &[32], &[32]]);
    let bound = 1.0 / 8f64.sqrt();
    assert!(named.iter().all(|(_, t)| t.data().iter().all(|v| v.abs() <= bound)));
    assert_eq!((m.state_size(), m.hidden_size(), m.num_layers()), (32, 8, 2));
    let g = rnn::<f64>(RnnKind::Gru, 5, 8, 1, 18);
    assert_eq!(g.named_tensors()[1].1.shape(), &[24, 8]);
    assert_eq!(g.state_size(), 8);
}

/// With H = 1 every gate is one number, so the gate order can be checked by hand.
#[test]
fn gate_order_matches_pytorch_by_hand() {
    let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
    let (x, h, c) = (0.7, -0.4, 0.9);
    for kind in [RnnKind::Lstm, RnnKind::Gru] {
        let mut m = rnn::<f64>(kind, 1, 1, 1, 19);
        let g = kind.gates();
        let wi: Vec<f64> = (0..g).map(|j| 0.3 + 0.2 * j as f64).collect();
        let wh: Vec<f64> = (0..g).map(|j| -0.5 + 0.3 * j as f64).collect();
        let bi: Vec<f64> = (0..g).map(|j| 0.1 * j as f64 - 0.1).collect();
        let bh: Vec<f64> = (0..g).map(|j| 0.05 - 0.07 * j as f64).collect();
        let l = &mut m.layers[0];
        l.weight_ih.value = Tensor::new(&[g, 1], wi.clone()).unwrap();
        l.weight_hh.value = Tensor::new(&[g, 1], wh.clone()).unwrap();
        l.bias_ih.value = Tensor::new(&[g], bi.clone()).unwrap();
        l.bias_hh.value = Tensor::new(&[g], bh.clone()).unwrap();
        let pre = |j: usize| wi[j] * x + bi[j] + wh[j] * h + bh[j];
        let want = match kind {
            RnnKind::Lstm => {
                let c2 = sig(pre(1)) * c + sig(pre(0)) * pre(2).tanh();
                vec![sig(pre(3)) * c2.tanh(), c2]
            }
            RnnKind::Gru => {
                let (r, z) = (sig(pre(0)), sig(pre(1)));
                let n = (wi[2] * x + bi[2] + r * (wh[2] * h + bh[2])).tanh();
                vec![(1.0 - z) * n + z * h]
            }
        };
        let mut state = if kind == RnnKind::Lstm { vec![h, c] } else { vec![h] };
        m.infer_step(&[x], 1, &mut state, &mut RnnScratch::default()).unwrap();
        let mut tape = Tape::new();
        let xv = tape.constant(Tensor::new(&[1, 1], vec![x]).unwrap());
        let sv = tape.constant(Tensor::new(&[1, want.len()], if kind == RnnKind::Lstm { vec![h, c] } else { vec![h] }).unwrap());
        let (_, s2) = m.step(&mut tape, xv, sv).unwrap();
        for (k, w) in want.iter().enumerate() {
            assert!(
                (state[k] - w).abs() < 1e-12 && (tape.value(s2).data()[k] - w).abs() < 1e-12,
                "{kind:?}[{k}]: {} / {} vs {w}",
                state[k],
                tape.value(s2).data()[k]
            );
        }
    }
}

/// Each recurrent cell learns to output its input from two steps earlier.
#[test]
fn learns_a_two_step_delay() {
    let (steps, b, delay, hidden) = (10, 32, 2, 16);
    for kind in [RnnKind::Lstm, RnnKind::Gru] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        let mut m: Rnn<f32> = Rnn::new(kind, 1, hidden, &mut rng).unwrap();
        let mut head: Linear<f32> = Linear::new(hidden, 1, true, &mut rng);
        let adam = || Optimizer::<f32>::new(OptimKind::adam(), ParamGroup::new("all", 1e-2)).unwrap();
        let (mut opt_rnn, mut opt_head) = (adam(), adam());
        let loss_of = |m: &Rnn<f32>, head: &Linear<f32>, rng: &mut rand_chacha::ChaCha8Rng| {
            let x: Vec<f32> = (0..steps * b).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
            let target = Tensor::new(&[(steps - delay) * b, 1], x[..(steps - delay) * b].to_vec()).unwrap();
            let mut tape = Tape::new();
            let xv = tape.constant(Tensor::new(&[steps, b, 1], x).unwrap());
            let h0 = tape.constant(m.zero_state(b));
            let (out, _) = m.forward_seq(&mut tape, xv, h0, None, None).unwrap();
            let flat = tape.reshape(out, &[steps * b, hidden]).unwrap();
            let late = tape.slice(flat, 0, delay * b, steps * b).unwrap();
            let y = head.forward(&mut tape, late).unwrap();
            let tv = tape.constant(target);
            let loss = tape.mse(y, tv).unwrap();
            (tape.value(loss).item().unwrap(), tape.backward(loss).unwrap())
        };
        let mut last = f32::INFINITY;
        for it in 0..400 {
            let (loss, grads) = loss_of(&m, &head, &mut rng);
            opt_rnn.step(&mut m, &grads).unwrap();
            opt_head.step(&mut head, &grads).unwrap();
            if it >= 390 {
                last = last.min(loss);
            }
        }
        // predicting zero scores 1/3 (the variance of U(−1, 1))
        let (eval, _) = loss_of(&m, &head, &mut rng);
        assert!(eval < 0.005, "{kind:?}: loss after training {eval} (best of last steps {last})");
    }
}

/// The unfused chain the fused cell replaces: gate slices of `gi + gh`, their activations,
/// `c' = f⊙c + i⊙g`, `h = o⊙tanh(c')`; returns `[h | c']`.
fn lstm_cell_unfused(tape: &mut Tape<f32>, gi: Var, gh: Var, c: Var, n: usize) -> Var {
    let g = tape.add(gi, gh).unwrap();
    let s: Vec<Var> = (0..4).map(|j| tape.slice(g, 1, j * n, (j + 1) * n).unwrap()).collect();
    let (i, f, gg, o) = (tape.sigmoid(s[0]), tape.sigmoid(s[1]), tape.tanh(s[2]), tape.sigmoid(s[3]));
    let fc = tape.mul(f, c).unwrap();
    let ig = tape.mul(i, gg).unwrap();
    let c2 = tape.add(fc, ig).unwrap();
    let tc = tape.tanh(c2);
    let h = tape.mul(o, tc).unwrap();
    tape.concat(&[h, c2], 1).unwrap()
}

#[test]
fn fused_lstm_cell_matches_the_unfused_chain() {
    let (b, n) = (37, 19);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut r = |len: usize, scale: f32| -> Vec<f32> { (0..len).map(|_| rng.random_range(-scale..scale)).collect() };
    let (gi, gh, c, seed) = (r(b * 4 * n, 4.0), r(b * 4 * n, 4.0), r(b * n, 2.0), r(b * 2 * n, 1.0));
    let run = |fused: bool| {
        let mut tape = Tape::<f32>::new();
        let vi = tape.leaf(Tensor::from_parts(vec![b, 4 * n], gi.clone()));
        let vh = tape.leaf(Tensor::from_parts(vec![b, 4 * n], gh.clone()));
        let vc = tape.leaf(Tensor::from_parts(vec![b, n], c.clone()));
        let out = if fused { tape.lstm_cell(vi, vh, vc).unwrap() } else { lstm_cell_unfused(&mut tape, vi, vh, vc, n) };
        let g = tape.backward_with(out, Tensor::from_parts(vec![b, 2 * n], seed.clone())).unwrap();
        let grads: Vec<Vec<f32>> = [vi, vh, vc].iter().map(|v| g.leaf_index(v.index()).unwrap().data().to_vec()).collect();
        (tape.value(out).data().to_vec(), grads)
    };
    // the chain's tanh is libm's, the cell's `fast_tanh` (≤ 3 ulp): agreement to a few ulp
    let close = |a: &[f32], b: &[f32], what: &str| {
        assert_eq!(a.len(), b.len());
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= 2e-6 * (1.0 + y.abs()), "{what}[{i}]: fused {x}, chain {y}");
        }
    };
    let (fused, unfused) = (run(true), run(false));
    close(&fused.0, &unfused.0, "value");
    for (k, name) in ["gi", "gh", "c"].iter().enumerate() {
        close(&fused.1[k], &unfused.1[k], &format!("gradient of {name}"));
    }
    // and the shapes are checked
    let mut tape = Tape::<f32>::new();
    let (a, cc) = (tape.constant(Tensor::zeros(&[2, 8])), tape.constant(Tensor::zeros(&[2, 3])));
    let e = tape.lstm_cell(a, a, cc).unwrap_err().to_string();
    assert!(e.contains("lstm_cell"), "{e}");
}

//! Finite-difference gradient checking in `f64`, in the manner of `torch.autograd.gradcheck`.
//!
//! Public so that users who write their own ops or modules can check them the same way.

use super::module::Module;
use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::Result;

/// Step of the central differences.
pub const EPS: f64 = 1e-6;
/// An element passes when `|analytic − numeric| ≤ ATOL + RTOL·|numeric|`.
pub const ATOL: f64 = 1e-5;
pub const RTOL: f64 = 1e-3;

/// Checks the gradient of `f` with respect to every element of every input.
///
/// `f` records a computation on a fresh tape from the inputs (given as leaves) and returns
/// its output of any shape; the checked scalar is `Σ wᵢ·outᵢ` with fixed weights wᵢ in
/// [0.5, 1.5], so that every output element contributes distinctly. Returns a message
/// naming the first failing input and element.
pub fn check(inputs: &[Tensor<f64>], f: impl Fn(&mut Tape<f64>, &[Var]) -> Result<Var>) -> std::result::Result<(), String> {
    let scalar = |tape: &mut Tape<f64>, vars: &[Var]| -> Result<Var> {
        let out = f(tape, vars)?;
        let shape = tape.value(out).shape().to_vec();
        let w = tape.constant(Tensor::from_fn(&shape, |i| 0.5 + ((i * 7919 + 13) % 101) as f64 / 100.0));
        let p = tape.mul(out, w)?;
        Ok(tape.sum(p))
    };
    let eval = |xs: &[Tensor<f64>]| -> Result<f64> {
        let mut tape = Tape::new();
        let vars: Vec<Var> = xs.iter().map(|x| tape.leaf(x.clone())).collect();
        let y = scalar(&mut tape, &vars)?;
        tape.value(y).item()
    };
    let mut tape = Tape::new();
    let vars: Vec<Var> = inputs.iter().map(|x| tape.leaf(x.clone())).collect();
    let y = scalar(&mut tape, &vars).map_err(|e| e.to_string())?;
    let grads = tape.backward(y).map_err(|e| e.to_string())?;
    let mut xs = inputs.to_vec();
    for (k, v) in vars.iter().enumerate() {
        let zeros = Tensor::zeros(inputs[k].shape());
        let analytic = grads.leaf_index(v.index()).unwrap_or(&zeros).clone();
        for i in 0..inputs[k].len() {
            let orig = xs[k].data()[i];
            xs[k].data_mut()[i] = orig + EPS;
            let fp = eval(&xs).map_err(|e| e.to_string())?;
            xs[k].data_mut()[i] = orig - EPS;
            let fm = eval(&xs).map_err(|e| e.to_string())?;
            xs[k].data_mut()[i] = orig;
            let num = (fp - fm) / (2.0 * EPS);
            let ana = analytic.data()[i];
            if !((ana - num).abs() <= ATOL + RTOL * num.abs()) {
                return Err(format!("input {k} (shape {:?}) element {i}: analytic {ana:.8e} vs numeric {num:.8e}", inputs[k].shape()));
            }
        }
    }
    Ok(())
}

/// A deterministic tensor with values spread over roughly `[-1, 1]`, distinct per `seed`,
/// for building test inputs.
pub fn sample(shape: &[usize], seed: u64) -> Tensor<f64> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    Tensor::from_fn(shape, |_| {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    })
}

/// Like [`check`], for a module: checks the gradient with respect to every element of every
/// parameter of `module` (by perturbing it in a copy) and of every input leaf.
/// `f(tape, module, inputs)` records the computation.
pub fn check_module<M: Module<f64> + Clone>(
    module: &M,
    inputs: &[Tensor<f64>],
    f: impl Fn(&mut Tape<f64>, &M, &[Var]) -> Result<Var>,
) -> std::result::Result<(), String> {
    let weights = |shape: &[usize]| Tensor::from_fn(shape, |i| 0.5 + ((i * 7919 + 13) % 101) as f64 / 100.0);
    let eval = |m: &M, xs: &[Tensor<f64>]| -> Result<f64> {
        let mut tape = Tape::new();
        let vars: Vec<Var> = xs.iter().map(|x| tape.leaf(x.clone())).collect();
        let out = f(&mut tape, m, &vars)?;
        let w = weights(tape.shape(out));
        Ok(tape.value(out).data().iter().zip(w.data()).map(|(a, b)| a * b).sum())
    };
    let mut tape = Tape::new();
    let vars: Vec<Var> = inputs.iter().map(|x| tape.leaf(x.clone())).collect();
    let out = f(&mut tape, module, &vars).map_err(|e| e.to_string())?;
    let w = weights(tape.shape(out));
    let grads = tape.backward_with(out, w).map_err(|e| e.to_string())?;
    let cmp = |what: &str, i: usize, ana: f64, num: f64| {
        if (ana - num).abs() <= ATOL + RTOL * num.abs() {
            Ok(())
        } else {
            Err(format!("{what} element {i}: analytic {ana:.8e} vs numeric {num:.8e}"))
        }
    };
    // parameters, in visiting order
    let mut names = Vec::new();
    module.visit("", &mut |n, p| names.push((n.to_string(), grads.param(p).cloned().unwrap_or_else(|| Tensor::zeros(p.value.shape())))));
    for (pi, (name, analytic)) in names.iter().enumerate() {
        for i in 0..analytic.len() {
            let at = |delta: f64| {
                let mut m = module.clone();
                let mut k = 0;
                m.visit_mut("", &mut |_, p| {
                    if k == pi {
                        p.value.data_mut()[i] += delta;
                    }
                    k += 1;
                });
                eval(&m, inputs).map_err(|e| e.to_string())
            };
            let num = (at(EPS)? - at(-EPS)?) / (2.0 * EPS);
            cmp(&format!("parameter `{name}`"), i, analytic.data()[i], num)?;
        }
    }
    let mut xs = inputs.to_vec();
    for (k, v) in vars.iter().enumerate() {
        let zeros = Tensor::zeros(inputs[k].shape());
        let analytic = grads.leaf_index(v.index()).unwrap_or(&zeros).clone();
        for i in 0..inputs[k].len() {
            let orig = xs[k].data()[i];
            xs[k].data_mut()[i] = orig + EPS;
            let fp = eval(module, &xs).map_err(|e| e.to_string())?;
            xs[k].data_mut()[i] = orig - EPS;
            let fm = eval(module, &xs).map_err(|e| e.to_string())?;
            xs[k].data_mut()[i] = orig;
            cmp(&format!("input {k}"), i, analytic.data()[i], (fp - fm) / (2.0 * EPS))?;
        }
    }
    Ok(())
}

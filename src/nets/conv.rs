//! Convolution layers and the encoders built from them: [`ConvEncoder`] turns depth images
//! `[N, C, H, W]` into a latent `[N, D]` (the parkour student's depth backbone), and
//! [`Conv1dEncoder`] does the same for motion windows `[N, features, frames]`.
//!
//! Layouts follow PyTorch (`nn.Conv2d` weight `[O, C, kh, kw]`, `nn.Conv1d` weight
//! `[O, C, k]`, bias `[O]`), and so does the default initialisation, `U(±1/√fan_in)` with
//! `fan_in = C·kh·kw`.

use super::init;
use super::linear::Activation;
use super::mlp::{Mlp, MlpConfig};
use super::module::{Module, Param, join};
use super::real::Real;
use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Output length of a convolution or pooling along one axis, `None` when the window does
/// not fit.
fn out_len(len: usize, k: usize, stride: usize, pad: usize) -> Option<usize> {
    (stride > 0 && k > 0 && len + 2 * pad >= k).then(|| (len + 2 * pad - k) / stride + 1)
}

/// A 2-D convolution. Parameter names: `weight`, `bias`.
#[derive(Clone, Debug)]
pub struct Conv2d<T> {
    /// `[O, C, kh, kw]`.
    pub weight: Param<T>,
    /// `[O]`.
    pub bias: Option<Param<T>>,
    /// `(rows, cols)`.
    pub stride: (usize, usize),
    /// Zero padding `(rows, cols)`.
    pub padding: (usize, usize),
}

impl<T: Real> Conv2d<T> {
    pub fn new(
        in_ch: usize,
        out_ch: usize,
        kernel: (usize, usize),
        stride: (usize, usize),
        padding: (usize, usize),
        rng: &mut impl rand::Rng,
    ) -> Self {
        let fan_in = in_ch * kernel.0 * kernel.1;
        let weight = Param::new(init::torch_default(&[out_ch, in_ch, kernel.0, kernel.1], fan_in, rng));
        let bias = Some(Param::new(init::torch_default(&[out_ch], fan_in, rng)));
        Conv2d { weight, bias, stride, padding }
    }
    pub fn in_channels(&self) -> usize {
        self.weight.value.shape()[1]
    }
    pub fn out_channels(&self) -> usize {
        self.weight.value.shape()[0]
    }
    /// Output `(oh, ow)` for an `h×w` input, `None` if the kernel does not fit.
    pub fn out_hw(&self, h: usize, w: usize) -> Option<(usize, usize)> {
        let s = self.weight.value.shape();
        Some((out_len(h, s[2], self.stride.0, self.padding.0)?, out_len(w, s[3], self.stride.1, self.padding.1)?))
    }
    /// `x [N, C, H, W] → [N, O, oh, ow]`.
    pub fn forward(&self, tape: &mut Tape<T>, x: Var) -> Result<Var> {
        let w = tape.param(&self.weight);
        let b = self.bias.as_ref().map(|b| tape.param(b));
        tape.conv2d(x, w, b, self.stride, self.padding)
    }
}

/// A 1-D convolution over the last axis. Parameter names: `weight`, `bias`.
#[derive(Clone, Debug)]
pub struct Conv1d<T> {
    /// `[O, C, k]`.
    pub weight: Param<T>,
    /// `[O]`.
    pub bias: Option<Param<T>>,
    pub stride: usize,
    pub padding: usize,
}

impl<T: Real> Conv1d<T> {
    pub fn new(in_ch: usize, out_ch: usize, kernel: usize, stride: usize, padding: usize, rng: &mut impl rand::Rng) -> Self {
        let fan_in = in_ch * kernel;
        let weight = Param::new(init::torch_default(&[out_ch, in_ch, kernel], fan_in, rng));
        let bias = Some(Param::new(init::torch_default(&[out_ch], fan_in, rng)));
        Conv1d { weight, bias, stride, padding }
    }
    pub fn out_channels(&self) -> usize {
        self.weight.value.shape()[0]
    }
    /// Output length for an input of length `l`, `None` if the kernel does not fit.
    pub fn out_len(&self, l: usize) -> Option<usize> {
        out_len(l, self.weight.value.shape()[2], self.stride, self.padding)
    }
    /// `x [N, C, L] → [N, O, L']`.
    pub fn forward(&self, tape: &mut Tape<T>, x: Var) -> Result<Var> {
        let w = tape.param(&self.weight);
        let b = self.bias.as_ref().map(|b| tape.param(b));
        tape.conv1d(x, w, b, self.stride, self.padding)
    }
}

/// Shape of a [`ConvEncoder`]. The per-layer lists (`channels`, `kernels`, `strides`,
/// `paddings`, `pools`) have one entry per conv layer; `paddings` and `pools` may be left
/// empty for "no padding" and "no pooling".
///
/// The default is the depth encoder of the parkour student: a 48×64 depth image →
/// conv 16@5×5 stride 2 → ELU → conv 32@3×3 stride 2 → ELU → flatten (32·10·14 = 4480) →
/// FC 128 → ELU → FC 32.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ConvEncoderConfig {
    /// Image channels (1 for one depth image, 4 for a stack of the last four). Default 1.
    pub in_channels: usize,
    /// Image rows. Default 48.
    pub height: usize,
    /// Image columns. Default 64.
    pub width: usize,
    /// Output channels of each conv layer. Default `[16, 32]`.
    pub channels: Vec<usize>,
    /// Square kernel size of each conv layer. Default `[5, 3]`.
    pub kernels: Vec<usize>,
    /// Stride of each conv layer. Default `[2, 2]`.
    pub strides: Vec<usize>,
    /// Zero padding of each conv layer; empty means none. Default empty.
    pub paddings: Vec<usize>,
    /// Max-pool window (its stride too) after each conv layer's activation; 0 or 1 means
    /// no pooling, empty means none anywhere. Default empty.
    pub pools: Vec<usize>,
    /// Activation after every conv layer and every hidden layer of the head. Default ELU.
    pub activation: Activation,
    /// Hidden widths of the MLP head after flattening. Default `[128]`.
    pub hidden: Vec<usize>,
    /// Output width D. Default 32.
    pub latent: usize,
    /// Activation on the latent. Default identity.
    pub output_activation: Activation,
}

impl Default for ConvEncoderConfig {
    fn default() -> Self {
        ConvEncoderConfig {
            in_channels: 1,
            height: 48,
            width: 64,
            channels: vec![16, 32],
            kernels: vec![5, 3],
            strides: vec![2, 2],
            paddings: Vec::new(),
            pools: Vec::new(),
            activation: Activation::Elu,
            hidden: vec![128],
            latent: 32,
            output_activation: Activation::Identity,
        }
    }
}

/// Shape of a [`Conv1dEncoder`], with the same conventions as [`ConvEncoderConfig`]. The
/// default reads 15-frame motion windows (VMP) of `in_channels` features per frame; set
/// `in_channels` to the robot's frame size.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Conv1dEncoderConfig {
    /// Features per frame. Default 32 (a placeholder: it depends on the robot).
    pub in_channels: usize,
    /// Frames per window. Default 15.
    pub length: usize,
    /// Output channels of each conv layer. Default `[64, 64]`.
    pub channels: Vec<usize>,
    /// Kernel size of each conv layer. Default `[3, 3]`.
    pub kernels: Vec<usize>,
    /// Stride of each conv layer. Default `[1, 2]`.
    pub strides: Vec<usize>,
    /// Zero padding of each conv layer; empty means none. Default `[1, 1]`.
    pub paddings: Vec<usize>,
    /// Activation after every conv layer and every hidden layer of the head. Default ELU.
    pub activation: Activation,
    /// Hidden widths of the MLP head. Default `[256]`.
    pub hidden: Vec<usize>,
    /// Output width D. Default 64 (VMP's latent size).
    pub latent: usize,
    /// Activation on the latent. Default identity.
    pub output_activation: Activation,
}

impl Default for Conv1dEncoderConfig {
    fn default() -> Self {
        Conv1dEncoderConfig {
            in_channels: 32,
            length: 15,
            channels: vec![64, 64],
            kernels: vec![3, 3],
            strides: vec![1, 2],
            paddings: vec![1, 1],
            activation: Activation::Elu,
            hidden: vec![256],
            latent: 64,
            output_activation: Activation::Identity,
        }
    }
}

fn config_err(field: &str, msg: String) -> Error {
    Error::Config { field: field.into(), msg }
}

/// Checks that the per-layer lists agree in length (optional ones may be empty).
fn check_lists(prefix: &str, n: usize, lists: &[(&str, usize, bool)]) -> Result<()> {
    if n == 0 {
        return Err(config_err(&format!("{prefix}.channels"), "needs at least one conv layer".into()));
    }
    for &(name, len, optional) in lists {
        if len != n && !(optional && len == 0) {
            return Err(config_err(&format!("{prefix}.{name}"), format!("has {len} entries, `channels` has {n}")));
        }
    }
    Ok(())
}

fn head<T: Real>(
    flat: usize,
    hidden: &[usize],
    latent: usize,
    act: Activation,
    out_act: Activation,
    rng: &mut impl rand::Rng,
) -> Result<Mlp<T>> {
    let sizes: Vec<usize> = std::iter::once(flat).chain(hidden.iter().copied()).chain(std::iter::once(latent)).collect();
    Mlp::new(MlpConfig { sizes, activation: act, layer_norm: false, output_activation: out_act }, rng)
}

/// Conv2d layers with activations (and optional max-pooling), then flatten and an MLP head:
/// `[N, C, H, W] → [N, latent]`. Parameter names: `convs.{i}.weight/bias`,
/// `head.layers.{j}.weight/bias`.
#[derive(Clone, Debug)]
pub struct ConvEncoder<T> {
    pub config: ConvEncoderConfig,
    pub convs: Vec<Conv2d<T>>,
    pub head: Mlp<T>,
}

impl<T: Real> ConvEncoder<T> {
    /// Errors (naming the field) when the lists disagree or a kernel does not fit.
    pub fn new(config: ConvEncoderConfig, rng: &mut impl rand::Rng) -> Result<Self> {
        let [c, h, w] = Self::feature_shape(&config)?;
        let mut convs = Vec::with_capacity(config.channels.len());
        let mut prev = config.in_channels;
        for (i, &o) in config.channels.iter().enumerate() {
            let (k, s, p) = (config.kernels[i], config.strides[i], config.paddings.get(i).copied().unwrap_or(0));
            convs.push(Conv2d::new(prev, o, (k, k), (s, s), (p, p), rng));
            prev = o;
        }
        let head = head(c * h * w, &config.hidden, config.latent, config.activation, config.output_activation, rng)?;
        Ok(ConvEncoder { config, convs, head })
    }

    /// `[channels, rows, cols]` of the last conv stage (what gets flattened), computed from
    /// the config alone.
    pub fn feature_shape(cfg: &ConvEncoderConfig) -> Result<[usize; 3]> {
        let n = cfg.channels.len();
        check_lists(
            "conv_encoder",
            n,
            &[
                ("kernels", cfg.kernels.len(), false),
                ("strides", cfg.strides.len(), false),
                ("paddings", cfg.paddings.len(), true),
                ("pools", cfg.pools.len(), true),
            ],
        )?;
        if cfg.in_channels == 0 || cfg.channels.contains(&0) {
            return Err(config_err("conv_encoder.channels", "channel counts must be non-zero".into()));
        }
        let (mut h, mut w) = (cfg.height, cfg.width);
        for i in 0..n {
            let (k, s, p) = (cfg.kernels[i], cfg.strides[i], cfg.paddings.get(i).copied().unwrap_or(0));
            let fit = |len| out_len(len, k, s, p);
            (h, w) = fit(h).zip(fit(w)).ok_or_else(|| {
                config_err(&format!("conv_encoder.kernels[{i}]"), format!("kernel {k} stride {s} padding {p} does not fit a {h}×{w} input"))
            })?;
            let pool = cfg.pools.get(i).copied().unwrap_or(0);
            if pool > 1 {
                (h, w) = out_len(h, pool, pool, 0)
                    .zip(out_len(w, pool, pool, 0))
                    .ok_or_else(|| config_err(&format!("conv_encoder.pools[{i}]"), format!("window {pool} does not fit a {h}×{w} map")))?;
            }
        }
        Ok([cfg.channels[n - 1], h, w])
    }

    /// Width of the flattened conv features.
    pub fn flat_dim(&self) -> usize {
        self.head.in_dim()
    }
    /// Elements of one input image, `C·H·W`.
    pub fn in_dim(&self) -> usize {
        self.config.in_channels * self.config.height * self.config.width
    }

    /// `x [N, C, H, W]` (or flat `[N, C·H·W]`, as observations arrive) → `[N, latent]`.
    pub fn forward(&self, tape: &mut Tape<T>, x: Var) -> Result<Var> {
        let cfg = &self.config;
        let s = tape.shape(x).to_vec();
        let want = [cfg.in_channels, cfg.height, cfg.width];
        let mut h = match s.len() {
            4 if s[1..] == want => x,
            2 if s[1] == self.in_dim() => tape.reshape(x, &[s[0], want[0], want[1], want[2]])?,
            _ => return Err(Error::shape("ConvEncoder::forward (input vs [N, C, H, W])", &s, &[s[0], want[0], want[1], want[2]])),
        };
        for (i, conv) in self.convs.iter().enumerate() {
            h = conv.forward(tape, h)?;
            h = cfg.activation.apply(tape, h);
            let pool = cfg.pools.get(i).copied().unwrap_or(0);
            if pool > 1 {
                h = tape.max_pool2d(h, pool, pool)?;
            }
        }
        let flat = tape.reshape(h, &[s[0], self.flat_dim()])?;
        self.head.forward(tape, flat)
    }

    /// Inference without gradients (on a throwaway tape; allocates).
    pub fn infer(&self, x: &Tensor<T>) -> Result<Tensor<T>> {
        let mut tape = Tape::new();
        let xv = tape.constant(x.clone());
        let y = self.forward(&mut tape, xv)?;
        Ok(tape.value(y).clone())
    }
}

/// Conv1d layers with activations, then flatten and an MLP head:
/// `[N, C, L] → [N, latent]`. Parameter names as in [`ConvEncoder`].
#[derive(Clone, Debug)]
pub struct Conv1dEncoder<T> {
    pub config: Conv1dEncoderConfig,
    pub convs: Vec<Conv1d<T>>,
    pub head: Mlp<T>,
}

impl<T: Real> Conv1dEncoder<T> {
    pub fn new(config: Conv1dEncoderConfig, rng: &mut impl rand::Rng) -> Result<Self> {
        let n = config.channels.len();
        check_lists(
            "conv1d_encoder",
            n,
            &[
                ("kernels", config.kernels.len(), false),
                ("strides", config.strides.len(), false),
                ("paddings", config.paddings.len(), true),
            ],
        )?;
        if config.in_channels == 0 || config.channels.contains(&0) {
            return Err(config_err("conv1d_encoder.channels", "channel counts must be non-zero".into()));
        }
        let (mut prev, mut len) = (config.in_channels, config.length);
        let mut convs = Vec::with_capacity(n);
        for (i, &o) in config.channels.iter().enumerate() {
            let conv = Conv1d::new(prev, o, config.kernels[i], config.strides[i], config.paddings.get(i).copied().unwrap_or(0), rng);
            len = conv.out_len(len).ok_or_else(|| {
                config_err(
                    &format!("conv1d_encoder.kernels[{i}]"),
                    format!("kernel {} stride {} does not fit length {len}", config.kernels[i], config.strides[i]),
                )
            })?;
            convs.push(conv);
            prev = o;
        }
        let head = head(prev * len, &config.hidden, config.latent, config.activation, config.output_activation, rng)?;
        Ok(Conv1dEncoder { config, convs, head })
    }
    /// `x [N, C, L]` (or flat `[N, C·L]`) → `[N, latent]`.
    pub fn forward(&self, tape: &mut Tape<T>, x: Var) -> Result<Var> {
        let (c, l) = (self.config.in_channels, self.config.length);
        let s = tape.shape(x).to_vec();
        let mut h = match s.len() {
            3 if s[1..] == [c, l] => x,
            2 if s[1] == c * l => tape.reshape(x, &[s[0], c, l])?,
            _ => return Err(Error::shape("Conv1dEncoder::forward (input vs [N, C, L])", &s, &[s[0], c, l])),
        };
        for conv in &self.convs {
            h = conv.forward(tape, h)?;
            h = self.config.activation.apply(tape, h);
        }
        let flat = tape.reshape(h, &[s[0], self.head.in_dim()])?;
        self.head.forward(tape, flat)
    }
}

crate::nets::module::weight_bias_module!(Conv2d, Conv1d);

macro_rules! encoder_module {
    ($($ty:ident),*) => {$(
        impl<T: Real> Module<T> for $ty<T> {
            fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param<T>)) {
                for (i, c) in self.convs.iter().enumerate() {
                    c.visit(&join(prefix, &format!("convs.{i}")), f);
                }
                self.head.visit(&join(prefix, "head"), f);
            }
            fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param<T>)) {
                for (i, c) in self.convs.iter_mut().enumerate() {
                    c.visit_mut(&join(prefix, &format!("convs.{i}")), f);
                }
                self.head.visit_mut(&join(prefix, "head"), f);
            }
        }
    )*};
}
encoder_module!(ConvEncoder, Conv1dEncoder);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::gradcheck::{check_module, sample};
    use crate::nets::{OptimKind, Optimizer, ParamGroup};
    use rand::{Rng, SeedableRng};

    fn rng(seed: u64) -> rand_chacha::ChaCha8Rng {
        rand_chacha::ChaCha8Rng::seed_from_u64(seed)
    }

    fn small(activation: Activation, pools: Vec<usize>) -> ConvEncoderConfig {
        ConvEncoderConfig {
            height: 8,
            width: 7,
            channels: vec![2, 3],
            kernels: vec![3, 3],
            strides: vec![1, 2],
            paddings: vec![0, 1],
            pools,
            activation,
            hidden: vec![],
            latent: 2,
            ..ConvEncoderConfig::default()
        }
    }

    #[test]
    fn conv_encoder_gradcheck() {
        // conv 3×3 → 2@6×5 → conv 3×3 stride 2 pad 1 → 3@3×3 → flatten 27 → linear 2
        let m: ConvEncoder<f64> = ConvEncoder::new(small(Activation::Tanh, vec![]), &mut rng(1)).unwrap();
        assert_eq!(m.flat_dim(), 27);
        check_module(&m, &[sample(&[2, 1, 8, 7], 2)], |t, m, v| m.forward(t, v[0])).unwrap();
        // with ELU and a 2×2 max-pool after the first conv: 2@6×5 → 2@3×2 → 3@2×1
        let m: ConvEncoder<f64> = ConvEncoder::new(small(Activation::Elu, vec![2, 0]), &mut rng(3)).unwrap();
        assert_eq!(m.flat_dim(), 6);
        check_module(&m, &[sample(&[2, 1, 8, 7], 4)], |t, m, v| m.forward(t, v[0])).unwrap();
    }

    #[test]
    fn conv1d_gradcheck() {
        let c: Conv1d<f64> = Conv1d::new(3, 4, 3, 2, 1, &mut rng(5));
        assert_eq!(c.out_len(9), Some(5));
        check_module(&c, &[sample(&[2, 3, 9], 6)], |t, m, v| m.forward(t, v[0])).unwrap();
        let cfg = Conv1dEncoderConfig {
            in_channels: 3,
            length: 6,
            channels: vec![2, 2],
            hidden: vec![3],
            latent: 2,
            activation: Activation::Tanh,
            ..Default::default()
        };
        let e: Conv1dEncoder<f64> = Conv1dEncoder::new(cfg, &mut rng(7)).unwrap();
        check_module(&e, &[sample(&[2, 3, 6], 8)], |t, m, v| m.forward(t, v[0])).unwrap();
    }

    #[test]
    fn default_depth_encoder_shapes() {
        let m: ConvEncoder<f32> = ConvEncoder::new(ConvEncoderConfig::default(), &mut rng(9)).unwrap();
        let mut tape = Tape::new();
        let x = tape.constant(sample(&[2, 1, 48, 64], 10).cast());
        let c1 = m.convs[0].forward(&mut tape, x).unwrap();
        assert_eq!(tape.shape(c1), &[2, 16, 22, 30]);
        let c2 = m.convs[1].forward(&mut tape, c1).unwrap();
        assert_eq!(tape.shape(c2), &[2, 32, 10, 14]);
        assert_eq!(m.flat_dim(), 4480);
        let y = m.forward(&mut tape, x).unwrap();
        assert_eq!(tape.shape(y), &[2, 32]);
        // flat observations are accepted and give the same latent
        let xf = tape.constant(sample(&[2, 48 * 64], 10).cast());
        let yf = m.forward(&mut tape, xf).unwrap();
        assert_eq!(tape.value(y).data(), tape.value(yf).data());
        assert_eq!(m.infer(&sample(&[2, 1, 48, 64], 10).cast()).unwrap().data(), tape.value(y).data());
        let bad = tape.constant(Tensor::zeros(&[2, 1, 64, 48]));
        assert!(m.forward(&mut tape, bad).is_err());
        // the 1-D encoder on 15-frame windows
        let e: Conv1dEncoder<f32> = Conv1dEncoder::new(Conv1dEncoderConfig::default(), &mut rng(11)).unwrap();
        assert_eq!(e.head.in_dim(), 64 * 8);
        let w = tape.constant(Tensor::zeros(&[3, 32, 15]));
        let z = e.forward(&mut tape, w).unwrap();
        assert_eq!(tape.shape(z), &[3, 64]);
    }

    #[test]
    fn config_geometry_errors_name_the_field_and_partial_configs_parse() {
        // extreme-parkour's backbone: 58×87 → conv 32@5 → pool 2 → conv 64@3
        let ep = ConvEncoderConfig {
            height: 58,
            width: 87,
            channels: vec![32, 64],
            kernels: vec![5, 3],
            strides: vec![1, 1],
            pools: vec![2, 0],
            ..Default::default()
        };
        assert_eq!(ConvEncoder::<f32>::feature_shape(&ep).unwrap(), [64, 25, 39]);
        let too_big = ConvEncoderConfig { kernels: vec![5, 30], ..Default::default() };
        let e = ConvEncoder::<f32>::new(too_big, &mut rng(0)).unwrap_err().to_string();
        assert!(e.contains("conv_encoder.kernels[1]"), "{e}");
        let short = ConvEncoderConfig { strides: vec![2], ..Default::default() };
        assert!(ConvEncoder::<f32>::new(short, &mut rng(0)).unwrap_err().to_string().contains("conv_encoder.strides"));
        let cfg: ConvEncoderConfig = serde_json::from_str(r#"{"latent": 16, "activation": "relu"}"#).unwrap();
        assert_eq!(cfg, ConvEncoderConfig { latent: 16, activation: Activation::Relu, ..Default::default() });
    }

    #[test]
    fn parameter_names_are_stable() {
        let m: ConvEncoder<f32> = ConvEncoder::new(small(Activation::Elu, vec![]), &mut rng(12)).unwrap();
        let names: Vec<String> = m.named_tensors().into_iter().map(|(n, _)| n).collect();
        assert_eq!(
            names,
            ["convs.0.weight", "convs.0.bias", "convs.1.weight", "convs.1.bias", "head.layers.0.weight", "head.layers.0.bias"]
        );
        // PyTorch's bound 1/√(C·kh·kw) for the second conv: 1/√18
        let w = &m.convs[1].weight.value;
        assert_eq!(w.shape(), &[3, 2, 3, 3]);
        assert!(w.data().iter().all(|v| v.abs() <= 1.0 / 18f32.sqrt()));
    }

    /// The encoder learns where the one bright pixel of a noisy 12×12 image is.
    #[test]
    fn learns_the_position_of_a_bright_pixel() {
        // padding 1 keeps the border pixels in view of both convs (without it the stride-2
        // conv never sees the last column of the first map and the loss stalls near 0.1)
        let cfg = ConvEncoderConfig {
            height: 12,
            width: 12,
            channels: vec![8, 8],
            kernels: vec![3, 3],
            strides: vec![1, 2],
            paddings: vec![1, 1],
            hidden: vec![32],
            latent: 2,
            ..Default::default()
        };
        let mut r = rng(13);
        let mut m: ConvEncoder<f32> = ConvEncoder::new(cfg, &mut r).unwrap();
        let mut adam = Optimizer::<f32>::new(OptimKind::adam(), ParamGroup::new("all", 1e-2)).unwrap();
        let batch = |r: &mut rand_chacha::ChaCha8Rng, n: usize| {
            let mut img: Vec<f32> = (0..n * 144).map(|_| r.random::<f32>() * 0.1).collect();
            let mut target = Vec::with_capacity(2 * n);
            for i in 0..n {
                let (y, x) = (r.random_range(0..12usize), r.random_range(0..12usize));
                img[i * 144 + y * 12 + x] = 1.0;
                target.extend([(x as f32 - 5.5) / 5.5, (y as f32 - 5.5) / 5.5]);
            }
            (Tensor::new(&[n, 1, 12, 12], img).unwrap(), Tensor::new(&[n, 2], target).unwrap())
        };
        let loss_of = |m: &ConvEncoder<f32>, x: Tensor<f32>, t: Tensor<f32>| {
            let mut tape = Tape::new();
            let (xv, tv) = (tape.constant(x), tape.constant(t));
            let y = m.forward(&mut tape, xv).unwrap();
            let loss = tape.mse(y, tv).unwrap();
            (tape.value(loss).item().unwrap(), tape.backward(loss).unwrap())
        };
        let (x_eval, t_eval) = batch(&mut r, 256);
        let (before, _) = loss_of(&m, x_eval.clone(), t_eval.clone());
        for _ in 0..400 {
            let (x, t) = batch(&mut r, 32);
            let (_, grads) = loss_of(&m, x, t);
            adam.step(&mut m, &grads).unwrap();
        }
        let (after, _) = loss_of(&m, x_eval, t_eval);
        // guessing the centre scores ≈ 0.39 (the variance of the normalised coordinates)
        assert!(after < 0.02, "loss {before} → {after}");
    }
}

/// The image part of an observation row: `count` images of `encoder.in_channels ×
/// encoder.height × encoder.width` values each (row-major, channel first), after the
/// proprioceptive values. TOML: `images = { count = 4, encoder = { … } }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImageInput {
    /// Images K per observation. Default 1.
    pub count: usize,
    /// The encoder shared over the K images (its latent width D per image). Default: the
    /// parkour depth encoder of [`ConvEncoderConfig::default`].
    pub encoder: ConvEncoderConfig,
}

impl Default for ImageInput {
    fn default() -> Self {
        ImageInput { count: 1, encoder: ConvEncoderConfig::default() }
    }
}

impl ImageInput {
    /// Errors naming `field` (the table this input sits in) when there are no images or the
    /// encoder does not fit them.
    pub fn validate(&self, field: &str) -> Result<()> {
        if self.count == 0 {
            return Err(config_err(&format!("{field}.count"), "must be ≥ 1".into()));
        }
        ConvEncoder::<f32>::feature_shape(&self.encoder)
            .map_err(|e| Error::Config { field: format!("{field}.encoder"), msg: e.to_string() })
            .map(drop)
    }
}

/// The front of a policy whose observation rows are `[P proprioceptive values | K images]`:
/// the images go through one shared [`ConvEncoder`] and the features are
/// `[normalized proprio (P) | K latents (K·D)]`, image-major. Parameters: the encoder's,
/// which the owner visits under `encoder`.
#[derive(Clone, Debug)]
pub struct ImageFront {
    pub encoder: ConvEncoder<f32>,
    /// Images K per row.
    pub count: usize,
    /// Proprioceptive values P at the start of a row.
    pub proprio_dim: usize,
}

impl ImageFront {
    /// The front of `obs_dim`-wide rows; errors naming `field` when the images do not fit.
    pub fn new(input: &ImageInput, obs_dim: usize, field: &str, rng: &mut impl rand::Rng) -> Result<Self> {
        input.validate(field)?;
        let encoder = ConvEncoder::new(input.encoder.clone(), rng)?;
        let img = input.count * encoder.in_dim();
        if img > obs_dim {
            return Err(config_err(
                field,
                format!("{} images of {} values do not fit in an observation of {obs_dim}", input.count, encoder.in_dim()),
            ));
        }
        Ok(ImageFront { encoder, count: input.count, proprio_dim: obs_dim - img })
    }
    /// Width of an observation row, `P + K·C·H·W`.
    pub fn obs_dim(&self) -> usize {
        self.proprio_dim + self.count * self.encoder.in_dim()
    }
    /// Width of the features, `P + K·D`.
    pub fn feature_dim(&self) -> usize {
        self.proprio_dim + self.count * self.encoder.head.out_dim()
    }

    /// Proprio rows `[rows × P]` (normalized by `norm`) and image rows `[rows·K × C·H·W]`.
    fn split(&self, raw: &[f32], rows: usize, norm: Option<&super::Normalizer>) -> Result<(Vec<f32>, Vec<f32>)> {
        let od = self.obs_dim();
        if raw.len() != rows * od {
            return Err(Error::shape("ImageFront (observation vs [rows, obs_dim])", &[raw.len()], &[rows, od]));
        }
        let p = self.proprio_dim;
        let mut proprio = Vec::with_capacity(rows * p);
        let mut images = Vec::with_capacity(rows * (od - p));
        for r in raw.chunks_exact(od) {
            proprio.extend_from_slice(&r[..p]);
            images.extend_from_slice(&r[p..]);
        }
        if let Some(n) = norm {
            n.normalize_inplace(&mut proprio)?;
        }
        Ok((proprio, images))
    }

    /// The features `[rows × (P + K·D)]` of raw rows into `out`, without a tape (the encoder
    /// runs on a throwaway tape); the arithmetic of [`ImageFront::forward`].
    pub fn infer_into(&self, raw: &[f32], rows: usize, norm: Option<&super::Normalizer>, out: &mut Vec<f32>) -> Result<()> {
        let (proprio, images) = self.split(raw, rows, norm)?;
        let (k, p) = (self.count, self.proprio_dim);
        let lat = self.encoder.infer(&Tensor::new(&[rows * k, self.encoder.in_dim()], images)?)?;
        let d = self.encoder.head.out_dim();
        out.clear();
        for r in 0..rows {
            out.extend_from_slice(&proprio[r * p..(r + 1) * p]);
            out.extend_from_slice(&lat.data()[r * k * d..(r + 1) * k * d]);
        }
        Ok(())
    }

    /// The features `[rows, P + K·D]` on the tape (the observations enter as constants).
    pub fn forward(&self, tape: &mut Tape<f32>, raw: &[f32], rows: usize, norm: Option<&super::Normalizer>) -> Result<Var> {
        let (proprio, images) = self.split(raw, rows, norm)?;
        let x = tape.constant(Tensor::new(&[rows * self.count, self.encoder.in_dim()], images)?);
        let lat = self.encoder.forward(tape, x)?;
        let lat = tape.reshape(lat, &[rows, self.count * self.encoder.head.out_dim()])?;
        if self.proprio_dim == 0 {
            return Ok(lat);
        }
        let p = tape.constant(Tensor::new(&[rows, self.proprio_dim], proprio)?);
        tape.concat(&[p, lat], 1)
    }
}

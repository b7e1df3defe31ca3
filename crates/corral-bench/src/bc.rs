//! `corral bench bc`: behaviour-cloning training steps per second on the CPU with candle (what
//! `corral bc train` runs), next to a plain-Rust forward + backward + Adam of the same MLP at
//! the same batch size, measured in the same run. Also the policy's per-step inference cost,
//! which bounds `corral bc eval`.
//!
//! Both train on the same synthetic regression data (random normalised states, targets a fixed
//! smooth function of them), so the figures do not depend on a dataset.

use std::time::Instant;

use crate::Context;
use corral_bc::model::{Architecture, Mlp, RELU};
use corral_bc::train::{FitOptions, Targets, TrainingData, fit};

/// Arguments of `corral bench bc`.
#[derive(Debug, clap::Args)]
pub struct BcBenchArgs {
    /// Batch sizes to measure, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "64,256")]
    pub batch_sizes: Vec<usize>,
    /// Hidden layer widths (the `corral bc train` default).
    #[arg(long, value_delimiter = ',', default_value = "128,128")]
    pub hidden: Vec<usize>,
    /// State values per sample (planar-arm reach: 18).
    #[arg(long, default_value_t = 18)]
    pub inputs: usize,
    /// Action outputs per sample (planar-arm reach: 2).
    #[arg(long, default_value_t = 2)]
    pub outputs: usize,
    /// Training samples in the synthetic set.
    #[arg(long, default_value_t = 8192)]
    pub samples: usize,
    /// Approximate wall time per measurement, seconds.
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
}

pub fn run(args: BcBenchArgs) -> crate::Result<()> {
    if args.batch_sizes.is_empty() || args.batch_sizes.contains(&0) {
        crate::bail!("--batch-sizes: give at least one batch size, none 0");
    }
    if args.inputs == 0 || args.outputs == 0 || args.samples == 0 || args.hidden.contains(&0) {
        crate::bail!("--inputs, --outputs, --samples and every --hidden width must be positive");
    }
    let arch = Architecture {
        inputs: args.inputs,
        hidden: args.hidden.clone(),
        outputs: args.outputs,
        activation: RELU.into(),
    };
    let data = synthetic(&arch, args.samples);
    println!(
        "MLP {} → {:?} → {} ({} parameters), ReLU, MSE, Adam; {} synthetic samples; {} threads \
         available",
        arch.inputs,
        arch.hidden,
        arch.outputs,
        arch.parameters(),
        args.samples,
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    println!();
    println!("| batch | candle steps/s | candle samples/s | plain Rust steps/s | candle / plain |");
    println!("|---:|---:|---:|---:|---:|");
    for &batch in &args.batch_sizes {
        let candle = candle_steps_per_s(&arch, &data, batch, args.seconds)?;
        let plain = plain_steps_per_s(&arch, &data, batch, args.seconds);
        #[allow(clippy::cast_precision_loss)]
        let samples = candle * batch as f64;
        println!(
            "| {batch} | {candle:.0} | {samples:.0} | {plain:.0} | {:.2} |",
            candle / plain
        );
    }
    println!();
    // Inference: one observation per call, as a rollout does.
    let model = Mlp::new(&arch, 1).context("while building the network")?;
    let row: Vec<f32> = data.x[..arch.inputs].to_vec();
    let calls = 2000;
    let start = Instant::now();
    let mut sink = 0.0f32;
    for _ in 0..calls {
        let out = model.predict(row.clone(), 1)?;
        sink += out.first().and_then(|r| r.first()).copied().unwrap_or(0.0);
    }
    let candle_us = start.elapsed().as_secs_f64() * 1e6 / f64::from(calls);
    let net = PlainMlp::new(&arch);
    let start = Instant::now();
    for _ in 0..calls {
        sink += net.forward_one(&row).first().copied().unwrap_or(0.0);
    }
    let plain_us = start.elapsed().as_secs_f64() * 1e6 / f64::from(calls);
    println!("| inference (batch 1) | candle µs/call | plain Rust µs/call | candle / plain |");
    println!("|---|---:|---:|---:|");
    println!(
        "| policy step | {candle_us:.1} | {plain_us:.2} | {:.1} |",
        candle_us / plain_us
    );
    // Keeps the loops from being optimised away.
    if sink.is_nan() {
        eprintln!("(non-finite outputs)");
    }
    Ok(())
}

/// Random normalised states; targets a smooth function of them in `[-1, 1]`.
fn synthetic(arch: &Architecture, samples: usize) -> TrainingData {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        #[allow(clippy::cast_precision_loss)]
        let unit = (state >> 11) as f64 / (1u64 << 53) as f64;
        (2.0 * unit - 1.0) as f32
    };
    let x: Vec<f32> = (0..samples * arch.inputs).map(|_| next()).collect();
    let mut values = Vec::with_capacity(samples * arch.outputs);
    for row in x.chunks(arch.inputs) {
        for o in 0..arch.outputs {
            let s: f32 = row.iter().skip(o).step_by(arch.outputs).sum();
            values.push(s.tanh());
        }
    }
    TrainingData {
        inputs: arch.inputs,
        x,
        targets: Targets::Continuous {
            outputs: arch.outputs,
            values,
        },
    }
}

/// Candle training steps per second at `batch`.
fn candle_steps_per_s(
    arch: &Architecture,
    data: &TrainingData,
    batch: usize,
    seconds: f64,
) -> crate::Result<f64> {
    let steps_per_epoch = data.len().div_ceil(batch);
    let model = Mlp::new(arch, 7)?;
    let options = |epochs| FitOptions {
        epochs,
        batch_size: batch,
        learning_rate: 1e-3,
        seed: 1,
    };
    // Warm-up and calibration: one epoch.
    let start = Instant::now();
    fit(&model, data, &options(1), &mut |_| {})?;
    let one = start.elapsed().as_secs_f64().max(1e-6);
    // Epoch counts are small positive integers.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let epochs = ((seconds / one).ceil() as usize).clamp(1, 1000);
    let start = Instant::now();
    fit(&model, data, &options(epochs), &mut |_| {})?;
    #[allow(clippy::cast_precision_loss)]
    let steps = (steps_per_epoch * epochs) as f64;
    Ok(steps / start.elapsed().as_secs_f64())
}

/// Plain-Rust training steps per second at `batch` (same data, order by stride).
fn plain_steps_per_s(arch: &Architecture, data: &TrainingData, batch: usize, seconds: f64) -> f64 {
    let Targets::Continuous { values, .. } = &data.targets else {
        return f64::NAN;
    };
    let mut net = PlainMlp::new(arch);
    let n = data.len();
    let mut xb = vec![0.0f32; batch * arch.inputs];
    let mut yb = vec![0.0f32; batch * arch.outputs];
    let mut cursor = 0usize;
    let mut step = |net: &mut PlainMlp| {
        let rows = batch.min(n);
        for r in 0..rows {
            let i = (cursor + r * 7919) % n;
            xb[r * arch.inputs..(r + 1) * arch.inputs]
                .copy_from_slice(&data.x[i * arch.inputs..(i + 1) * arch.inputs]);
            yb[r * arch.outputs..(r + 1) * arch.outputs]
                .copy_from_slice(&values[i * arch.outputs..(i + 1) * arch.outputs]);
        }
        cursor = (cursor + rows) % n;
        net.train_step(&xb[..rows * arch.inputs], &yb[..rows * arch.outputs], rows);
    };
    for _ in 0..20 {
        step(&mut net);
    }
    let start = Instant::now();
    let mut steps = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        for _ in 0..20 {
            step(&mut net);
        }
        steps += 20;
    }
    #[allow(clippy::cast_precision_loss)]
    let rate = steps as f64 / start.elapsed().as_secs_f64();
    rate
}

/// The baseline: the same MLP with hand-written loops (row-major `[out, in]` weights), MSE,
/// Adam (β 0.9/0.999, ε 1e-8, lr 1e-3).
struct PlainMlp {
    sizes: Vec<(usize, usize)>,
    weights: Vec<Vec<f32>>,
    biases: Vec<Vec<f32>>,
    /// Adam moments, per parameter tensor (weights then bias per layer).
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
    t: i32,
}

impl PlainMlp {
    fn new(arch: &Architecture) -> Self {
        let sizes = arch.layer_sizes();
        let mut seed = 0x9e37_79b9u32;
        let mut weights = Vec::new();
        let mut biases = Vec::new();
        for &(i, o) in &sizes {
            #[allow(clippy::cast_precision_loss)]
            let bound = 1.0 / (i as f32).sqrt();
            let mut draw = |k: usize| -> Vec<f32> {
                (0..k)
                    .map(|_| {
                        seed ^= seed << 13;
                        seed ^= seed >> 17;
                        seed ^= seed << 5;
                        #[allow(clippy::cast_precision_loss)]
                        let u = seed as f32 / u32::MAX as f32;
                        (2.0 * u - 1.0) * bound
                    })
                    .collect()
            };
            weights.push(draw(i * o));
            biases.push(draw(o));
        }
        let shapes: Vec<usize> = sizes.iter().flat_map(|&(i, o)| [i * o, o]).collect();
        PlainMlp {
            sizes,
            weights,
            biases,
            m: shapes.iter().map(|&k| vec![0.0; k]).collect(),
            v: shapes.iter().map(|&k| vec![0.0; k]).collect(),
            t: 0,
        }
    }

    /// `out[r, o] = Σ_i x[r, i] w[o, i] + b[o]`.
    fn dense(x: &[f32], w: &[f32], b: &[f32], rows: usize, i: usize, o: usize) -> Vec<f32> {
        let mut out = vec![0.0f32; rows * o];
        for r in 0..rows {
            let xr = &x[r * i..(r + 1) * i];
            for (k, slot) in out[r * o..(r + 1) * o].iter_mut().enumerate() {
                let wk = &w[k * i..(k + 1) * i];
                *slot = b[k] + xr.iter().zip(wk).map(|(a, b)| a * b).sum::<f32>();
            }
        }
        out
    }

    fn forward_one(&self, x: &[f32]) -> Vec<f32> {
        let mut h = x.to_vec();
        let last = self.sizes.len() - 1;
        for (l, &(i, o)) in self.sizes.iter().enumerate() {
            h = Self::dense(&h, &self.weights[l], &self.biases[l], 1, i, o);
            if l < last {
                h.iter_mut().for_each(|v| *v = v.max(0.0));
            }
        }
        h
    }

    fn train_step(&mut self, x: &[f32], y: &[f32], rows: usize) {
        let last = self.sizes.len() - 1;
        // Forward, keeping every layer's input.
        let mut acts: Vec<Vec<f32>> = vec![x.to_vec()];
        for (l, &(i, o)) in self.sizes.iter().enumerate() {
            let mut h = Self::dense(&acts[l], &self.weights[l], &self.biases[l], rows, i, o);
            if l < last {
                h.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            acts.push(h);
        }
        // d(mean squared error)/d(output).
        let out = &acts[self.sizes.len()];
        #[allow(clippy::cast_precision_loss)]
        let scale = 2.0 / out.len() as f32;
        let mut delta: Vec<f32> = out.iter().zip(y).map(|(p, t)| scale * (p - t)).collect();
        self.t += 1;
        for l in (0..self.sizes.len()).rev() {
            let (i, o) = self.sizes[l];
            let input = &acts[l];
            let mut gw = vec![0.0f32; i * o];
            let mut gb = vec![0.0f32; o];
            for r in 0..rows {
                let dr = &delta[r * o..(r + 1) * o];
                let xr = &input[r * i..(r + 1) * i];
                for (k, &d) in dr.iter().enumerate() {
                    gb[k] += d;
                    for (g, &a) in gw[k * i..(k + 1) * i].iter_mut().zip(xr) {
                        *g += d * a;
                    }
                }
            }
            if l > 0 {
                let mut prev = vec![0.0f32; rows * i];
                for r in 0..rows {
                    let dr = &delta[r * o..(r + 1) * o];
                    let pr = &mut prev[r * i..(r + 1) * i];
                    for (k, &d) in dr.iter().enumerate() {
                        for (p, &w) in pr.iter_mut().zip(&self.weights[l][k * i..(k + 1) * i]) {
                            *p += d * w;
                        }
                    }
                    // ReLU: no gradient where the activation was clamped to 0.
                    for (p, &a) in pr.iter_mut().zip(&input[r * i..(r + 1) * i]) {
                        if a <= 0.0 {
                            *p = 0.0;
                        }
                    }
                }
                delta = prev;
            }
            let t = self.t;
            adam(
                &mut self.weights[l],
                &gw,
                &mut self.m[2 * l],
                &mut self.v[2 * l],
                t,
            );
            adam(
                &mut self.biases[l],
                &gb,
                &mut self.m[2 * l + 1],
                &mut self.v[2 * l + 1],
                t,
            );
        }
    }
}

fn adam(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], t: i32) {
    let (lr, b1, b2, eps) = (1e-3f32, 0.9f32, 0.999f32, 1e-8f32);
    let c1 = 1.0 / (1.0 - b1.powi(t));
    let c2 = 1.0 / (1.0 - b2.powi(t));
    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        *m = b1 * *m + (1.0 - b1) * g;
        *v = b2 * *v + (1.0 - b2) * g * g;
        *p -= lr * (*m * c1) / ((*v * c2).sqrt() + eps);
    }
}

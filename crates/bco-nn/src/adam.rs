//! Adam, the one optimizer of every network bco trains on its MLP kernel: the moments kept
//! beside the weights in plain `Vec`s and stepped in one pass over each parameter's memory.
//!
//! The arithmetic is PyTorch's and burn's Adam operation for operation in f32 (betas 0.9 /
//! 0.999, no weight decay, no AMSGrad): the bias corrections folded into one factor and into
//! epsilon as burn folds them (a test steps both and compares the bits).
//!
//! Parameters are identified by their place: the order in which a learner hands its slices to
//! [`Adam::step`] (layer by layer, weight then bias), as PyTorch's `optimizer.state_dict()`
//! numbers them; the saved state ([`Adam::save`]) keeps that order.

use std::path::Path;

use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use crate::NnError;
use crate::kernel::LayerGrad;
use crate::mlp::Dense;

/// The `format` of a saved state's metadata.
const FORMAT: &str = "bco-adam";

/// Adam's state for a list of parameter slices: the steps taken and each slice's moments.
#[derive(Clone, Debug, PartialEq)]
pub struct Adam {
    epsilon: f32,
    /// Steps taken; the next step's bias corrections use `time + 1`.
    time: usize,
    /// First and second moments, one pair per parameter slice, in the order stepped.
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
}

/// The per-step scalars of [`adam_loop`].
struct Constants {
    beta_1: f32,
    beta_2: f32,
    f1: f32,
    f2: f32,
    combined_factor: f32,
    eps: f32,
    lr: f32,
}

/// Adam's update, element by element, operation for operation as burn's and PyTorch's.
#[inline(always)]
fn adam_elements(param: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32], c: &Constants) {
    for (((p, &g), m), v) in param.iter_mut().zip(grad).zip(m).zip(v) {
        *m = *m * c.beta_1 + g * c.f1;
        *v = *v * c.beta_2 + (g * g) * c.f2;
        let delta = (*m * c.combined_factor) / (v.sqrt() + c.eps);
        *p -= delta * c.lr;
    }
}

/// [`adam_elements`] compiled for a wider vector unit: AVX-512 (16 lanes) and, for CPUs
/// without it, AVX2 (8 lanes), the same IEEE operations (Rust never contracts a multiply and an
/// add into an FMA, so the bits are those of the scalar loop).
macro_rules! adam_elements_with {
    ($name:ident, $feature:literal) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        fn $name(param: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32], c: &Constants) {
            adam_elements(param, grad, m, v, c)
        }
    };
}
adam_elements_with!(adam_elements_avx512, "avx512f");
adam_elements_with!(adam_elements_avx2, "avx2");

fn adam_loop(param: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32], c: &Constants) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked on the line above).
            unsafe { adam_elements_avx512(param, grad, m, v, c) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked on the line above).
            unsafe { adam_elements_avx2(param, grad, m, v, c) };
            return;
        }
    }
    adam_elements(param, grad, m, v, c)
}

impl Adam {
    /// Zero moments for parameter slices of these lengths.
    pub fn new(epsilon: f32, sizes: impl IntoIterator<Item = usize>) -> Self {
        let m: Vec<Vec<f32>> = sizes.into_iter().map(|n| vec![0.0; n]).collect();
        Self {
            epsilon,
            time: 0,
            v: m.clone(),
            m,
        }
    }

    /// Zero moments for one net's layers (weight, then bias, layer by layer).
    pub fn for_layers(epsilon: f32, layers: &[Dense]) -> Self {
        Self::new(epsilon, slice_sizes(layers))
    }

    /// One step of every slice: `params[i] -= lr * m_hat / (sqrt(v_hat) + eps)` with `grads[i]`,
    /// subnormals flushed (as every gradient step of bco is, [`crate::FlushSubnormals`]).
    pub fn step<'p, 'g>(
        &mut self,
        lr: f64,
        params: impl IntoIterator<Item = &'p mut [f32]>,
        grads: impl IntoIterator<Item = &'g [f32]>,
    ) {
        let _flush = crate::FlushSubnormals::new();
        self.time += 1;
        let c = Constants::at(self.time, lr as f32, self.epsilon);
        let mut n = 0;
        for (((p, g), m), v) in params
            .into_iter()
            .zip(grads)
            .zip(&mut self.m)
            .zip(&mut self.v)
        {
            debug_assert!(p.len() == g.len() && p.len() == m.len());
            adam_loop(p, g, m, v, &c);
            n += 1;
        }
        debug_assert_eq!(n, self.m.len(), "one gradient per parameter slice");
    }

    /// One step of one net's layers with the kernel's gradients (`grads[k]`: layer `k`'s).
    pub fn step_layers(&mut self, lr: f64, layers: &mut [Dense], grads: &[LayerGrad]) {
        let params = layers.iter_mut().flat_map(Dense::parts_mut);
        self.step(lr, params, grads.iter().flat_map(LayerGrad::slices));
    }

    /// The state as a safetensors file: `{i}.exp_avg` and `{i}.exp_avg_sq` (PyTorch's names
    /// for the moments) for slice `i`, the step count in the metadata.
    pub fn save(&self, path: &Path) -> Result<(), NnError> {
        let write_err = |why: String| NnError::OptimizerState {
            path: path.to_path_buf(),
            why: format!("not written: {why}"),
        };
        let bytes: Vec<(String, Vec<u8>)> = self
            .m
            .iter()
            .zip(&self.v)
            .enumerate()
            .flat_map(|(i, (m, v))| {
                [(format!("{i}.exp_avg"), m), (format!("{i}.exp_avg_sq"), v)]
                    .map(|(name, x)| (name, crate::io::bytes_of(x)))
            })
            .collect();
        let views = bytes
            .iter()
            .map(|(name, b)| {
                TensorView::new(Dtype::F32, vec![b.len() / 4], b)
                    .map(|view| (name.clone(), view))
                    .map_err(|e| write_err(e.to_string()))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let metadata = [
            ("format".to_string(), FORMAT.to_string()),
            ("step".to_string(), self.time.to_string()),
            ("params".to_string(), self.m.len().to_string()),
        ];
        let data = safetensors::serialize(views, Some(metadata.into_iter().collect()))
            .map_err(|e| write_err(e.to_string()))?;
        bco_demos::atomic::write_bytes(path, &data).map_err(|e| write_err(e.to_string()))
    }

    /// A state saved by [`Adam::save`], checked to step slices of these lengths.
    pub fn load(path: &Path, epsilon: f32, sizes: &[usize]) -> Result<Self, NnError> {
        let bad = |why: String| NnError::OptimizerState {
            path: path.to_path_buf(),
            why: format!("{why}; delete the checkpoint to start the run afresh"),
        };
        let bytes = std::fs::read(path).map_err(|e| bad(e.to_string()))?;
        let (_, header) = SafeTensors::read_metadata(&bytes)
            .map_err(|e| bad(format!("not an optimizer state ({e})")))?;
        let meta = header.metadata().clone().unwrap_or_default();
        if meta.get("format").map(String::as_str) != Some(FORMAT) {
            return Err(bad(format!("not a {FORMAT} optimizer state")));
        }
        let count = |key: &str| -> Result<usize, NnError> {
            meta.get(key)
                .and_then(|s| s.parse().ok())
                .ok_or_else(|| bad(format!("its metadata lacks a whole number \"{key}\"")))
        };
        let (time, params) = (count("step")?, count("params")?);
        if params != sizes.len() {
            return Err(bad(format!(
                "it holds {params} parameters' moments, the networks have {}",
                sizes.len()
            )));
        }
        let st = SafeTensors::deserialize(&bytes).map_err(|e| bad(e.to_string()))?;
        let read = |name: String, len: usize| -> Result<Vec<f32>, NnError> {
            let t = st
                .tensor(&name)
                .map_err(|_| bad(format!("it has no tensor {name}")))?;
            if t.dtype() != Dtype::F32 || t.data().len() != 4 * len {
                return Err(bad(format!(
                    "{name} is not {len} float32 values: the networks have changed shape"
                )));
            }
            Ok(crate::io::f32s(t.data()))
        };
        let mut state = Self::new(epsilon, sizes.iter().copied());
        state.time = time;
        for (i, &len) in sizes.iter().enumerate() {
            state.m[i] = read(format!("{i}.exp_avg"), len)?;
            state.v[i] = read(format!("{i}.exp_avg_sq"), len)?;
        }
        Ok(state)
    }
}

/// The lengths of one net's parameter slices: weight, then bias, layer by layer.
pub fn slice_sizes(layers: &[Dense]) -> impl Iterator<Item = usize> + '_ {
    layers.iter().flat_map(|l| [l.w.len(), l.b.len()])
}

impl Constants {
    /// The scalars of step `time` (counting from 1), computed as burn computes them.
    fn at(time: usize, lr: f32, epsilon: f32) -> Self {
        let (beta_1, beta_2) = (0.9f32, 0.999f32);
        let bias_correction2_sqrt = (1.0 - beta_2.powi(time as i32)).sqrt();
        Self {
            beta_1,
            beta_2,
            f1: 1.0 - beta_1,
            f2: 1.0 - beta_2,
            combined_factor: bias_correction2_sqrt / (1.0 - beta_1.powi(time as i32)),
            eps: epsilon * bias_correction2_sqrt,
            lr,
        }
    }
}

#[cfg(test)]
mod tests {
    use burn::optim::{AdamConfig, ModuleOptimizer};
    use burn::tensor::Device;

    use super::Adam;
    use crate::BurnMlp;
    use crate::kernel::LayerGrad;
    use crate::mlp::Dense;
    use crate::tests::bits;

    fn layers() -> Vec<Dense> {
        let mut rng = bco_envs::seeded_rng(1);
        crate::init_layers(&[5, 7, 3], &mut rng)
    }

    /// Step `t`'s gradients: values of both signs and many magnitudes.
    fn grads(layers: &[Dense], t: usize) -> Vec<LayerGrad> {
        let g = |n: usize, k: usize| -> Vec<f32> {
            (0..n)
                .map(|i| ((i * 7 + k * 13 + t * 3) as f32).sin() * 10f32.powi((i % 5) as i32 - 3))
                .collect()
        };
        layers
            .iter()
            .enumerate()
            .map(|(k, l)| LayerGrad {
                w: g(l.w.len(), 2 * k),
                b: g(l.b.len(), 2 * k + 1),
            })
            .collect()
    }

    #[test]
    fn adam_gives_burns_bits() {
        let device = Device::flex().autodiff();
        let mut optim: ModuleOptimizer = AdamConfig::new().with_epsilon(1e-8).init();
        let mut ours = layers();
        let mut net = BurnMlp::from_dense(&ours, &device);
        let mut adam = Adam::for_layers(1e-8, &ours);
        // Both optimizers take the same gradients (they depend on the shapes alone).
        for t in 0..6 {
            let g = grads(&ours, t);
            adam.step_layers(1e-2, &mut ours, &g);
            net = optim.step(1e-2, net.clone(), net.gradients(&g, &device));
        }
        let expected = net.to_dense().expect("read weights");
        assert_eq!(bits(&ours), bits(&expected), "same arithmetic, same bits");
    }

    #[test]
    fn a_saved_state_loads_back_and_a_misfit_one_is_refused() {
        let mut net = layers();
        let mut adam = Adam::for_layers(1e-7, &net);
        for t in 0..3 {
            let g = grads(&net, t);
            adam.step_layers(1e-3, &mut net, &g);
        }
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("adam.safetensors");
        adam.save(&path).expect("save");
        let sizes: Vec<usize> = super::slice_sizes(&net).collect();
        assert_eq!(Adam::load(&path, 1e-7, &sizes).expect("load"), adam);

        let err = Adam::load(&path, 1e-7, &sizes[..2]).expect_err("fewer slices");
        let msg = err.to_string();
        assert!(
            msg.contains("holds 4 parameters' moments, the networks have 2"),
            "{msg}"
        );
        assert!(msg.contains("delete the checkpoint"), "{msg}");
        let mut wider = sizes.clone();
        wider[0] += 1;
        let msg = Adam::load(&path, 1e-7, &wider)
            .expect_err("wider")
            .to_string();
        assert!(msg.contains("0.exp_avg is not 36 float32 values"), "{msg}");
        std::fs::write(&path, b"not safetensors").expect("write");
        let msg = Adam::load(&path, 1e-7, &sizes)
            .expect_err("junk")
            .to_string();
        assert!(msg.contains("not an optimizer state"), "{msg}");
        assert!(
            msg.contains("adam.safetensors: not a usable optimizer state"),
            "{msg}"
        );
    }

    #[test]
    fn a_step_flushes_subnormals() {
        // A gradient of 1e-38 makes a subnormal first moment (1e-39), flushed to zero.
        let mut adam = Adam::new(1e-8, [1]);
        let mut p = [1.0f32];
        adam.step(1e-3, [&mut p[..]], [&[1e-38f32][..]]);
        if cfg!(target_arch = "x86_64") {
            assert_eq!(adam.m[0], [0.0]);
        }
    }

    #[test]
    fn subnormals_flush_only_while_the_guard_lives() {
        let tiny = std::hint::black_box(f32::MIN_POSITIVE);
        let half = std::hint::black_box(0.5f32);
        assert!(tiny * half > 0.0, "IEEE subnormal before");
        {
            let _flush = crate::FlushSubnormals::new();
            if cfg!(target_arch = "x86_64") {
                assert_eq!(std::hint::black_box(tiny) * half, 0.0);
            }
        }
        assert!(
            std::hint::black_box(tiny) * half > 0.0,
            "IEEE subnormal after"
        );
    }
}

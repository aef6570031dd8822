//! Adam, fused into one pass over each parameter on the CPU.
//!
//! burn's `Adam` spends about 13 tensor operations (and five fresh buffers) per parameter per
//! step; at our network sizes that was 16% of a SAC gradient step on the flex backend. This is
//! the same optimizer with the same arithmetic, operation for operation in f32 (so it gives the
//! same bits as burn's), and the same state type (so optimizer records saved by either load in
//! the other), done in one loop over the parameter's memory. On any other device it hands the
//! step to burn's `Adam` unchanged.

use burn::optim::{Adam, AdamConfig, AdamState, AdaptiveMomentumState, LearningRate, Optimizer};
use burn::tensor::{DType, Device, Tensor, TensorData};

/// Adam (PyTorch's betas 0.9 / 0.999) with this epsilon, no weight decay, no AMSGrad.
#[derive(Clone)]
pub struct FusedAdam {
    beta_1: f32,
    beta_2: f32,
    epsilon: f32,
    /// burn's Adam with the same settings, for devices other than the CPU.
    fallback: Adam,
}

impl FusedAdam {
    pub fn new(epsilon: f32) -> Self {
        Self {
            beta_1: 0.9,
            beta_2: 0.999,
            epsilon,
            fallback: AdamConfig::new().with_epsilon(epsilon).build(),
        }
    }

    /// burn's module optimizer stepping every parameter with this Adam.
    pub fn module_optimizer(epsilon: f32) -> burn::optim::ModuleOptimizer {
        burn::optim::ModuleOptimizer::from(Self::new(epsilon))
    }
}

/// The values of a tensor's data (`into_data` takes over its memory without a copy where the
/// backend allows: flex does for a contiguous tensor nobody else holds). The step writes the
/// new values into that memory and hands the same buffers back, where copying each parameter,
/// gradient and moment out to a `Vec` and back cost more than the update itself.
fn f32s(data: &TensorData) -> &[f32] {
    data.as_slice()
        .expect("FusedAdam::step checked that every tensor is f32")
}

fn f32s_mut(data: &mut TensorData) -> &mut [f32] {
    data.as_mut_slice()
        .expect("FusedAdam::step checked that every tensor is f32")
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

/// burn's Adam update, element by element, operation for operation.
#[inline(always)]
fn adam_elements(param: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32], c: &Constants) {
    for (((p, &g), m), v) in param.iter_mut().zip(grad).zip(m).zip(v) {
        *m = *m * c.beta_1 + g * c.f1;
        *v = *v * c.beta_2 + (g * g) * c.f2;
        let delta = (*m * c.combined_factor) / (v.sqrt() + c.eps);
        *p -= delta * c.lr;
    }
}

/// [`adam_elements`] compiled for AVX-512 (16 lanes of the same IEEE operations: Rust never
/// contracts a multiply and an add into an FMA, so the bits are those of the scalar loop).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn adam_elements_avx512(
    param: &mut [f32],
    grad: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    c: &Constants,
) {
    adam_elements(param, grad, m, v, c)
}

/// [`adam_elements`] compiled for AVX2 (8 lanes, the same bits), for CPUs without AVX-512.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn adam_elements_avx2(
    param: &mut [f32],
    grad: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    c: &Constants,
) {
    adam_elements(param, grad, m, v, c)
}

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

/// One Adam step of PyTorch's defaults (betas 0.9 / 0.999, no weight decay) on plain slices,
/// `time` counting from 1: the arithmetic of [`FusedAdam`]'s step, for the CPU trainer
/// (`crate::cpu_fit`), which keeps its parameters and moments in `Vec`s.
pub(crate) fn adam_slices(
    param: &mut [f32],
    grad: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    time: usize,
    lr: f32,
    epsilon: f32,
) {
    let (beta_1, beta_2) = (0.9f32, 0.999f32);
    let bias_correction2_sqrt = (1.0 - beta_2.powi(time as i32)).sqrt();
    let c = Constants {
        beta_1,
        beta_2,
        f1: 1.0 - beta_1,
        f2: 1.0 - beta_2,
        combined_factor: bias_correction2_sqrt / (1.0 - beta_1.powi(time as i32)),
        eps: epsilon * bias_correction2_sqrt,
        lr,
    };
    adam_loop(param, grad, m, v, &c);
}

impl Optimizer for FusedAdam {
    type State<const D: usize> = AdamState<D>;

    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<D>,
        grad: Tensor<D>,
        state: Option<Self::State<D>>,
    ) -> (Tensor<D>, Option<Self::State<D>>) {
        let device = tensor.device();
        let f32_state = state.as_ref().is_none_or(|s| {
            s.momentum.max_moment_2.is_none()
                && s.momentum.moment_1.dtype() == DType::F32
                && s.momentum.moment_2.dtype() == DType::F32
        });
        if device != Device::flex()
            || tensor.dtype() != DType::F32
            || grad.dtype() != DType::F32
            || !f32_state
        {
            return self.fallback.step(lr, tensor, grad, state);
        }
        let shape = tensor.shape();
        let (time, mut m, mut v) = match state {
            Some(s) => (
                s.momentum.time + 1,
                s.momentum.moment_1.into_data(),
                s.momentum.moment_2.into_data(),
            ),
            // burn's first step, m = g (1 - beta_1), is this loop's from zero moments.
            None => (
                1,
                TensorData::zeros::<f32, _>(shape.clone()),
                TensorData::zeros::<f32, _>(shape.clone()),
            ),
        };
        let mut param = tensor.into_data();
        let grad = grad.into_data();
        // burn's scalars, computed as burn computes them.
        let bias_correction2_sqrt = (1.0 - self.beta_2.powi(time as i32)).sqrt();
        let combined_factor = bias_correction2_sqrt / (1.0 - self.beta_1.powi(time as i32));
        let eps = self.epsilon * bias_correction2_sqrt;
        let c = Constants {
            beta_1: self.beta_1,
            beta_2: self.beta_2,
            f1: 1.0 - self.beta_1,
            f2: 1.0 - self.beta_2,
            combined_factor,
            eps,
            lr: lr as f32,
        };
        let _flush = super::FlushSubnormals::new();
        adam_loop(
            f32s_mut(&mut param),
            f32s(&grad),
            f32s_mut(&mut m),
            f32s_mut(&mut v),
            &c,
        );
        let tensor = |data: TensorData| Tensor::from_data(data, &device);
        let state = AdamState::new(AdaptiveMomentumState::new(time, tensor(m), tensor(v)));
        (tensor(param), Some(state))
    }

    fn to_device<const D: usize>(state: Self::State<D>, device: &Device) -> Self::State<D> {
        <Adam as Optimizer>::to_device(state, device)
    }
}

#[cfg(test)]
mod tests {
    use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
    use burn::tensor::{Device, Tensor, TensorData};
    use rand::Rng;

    use super::FusedAdam;
    use crate::BurnMlp;
    use crate::mlp::Dense;

    fn model(seed: u64, device: &Device) -> BurnMlp {
        let mut rng = bco_envs::seeded_rng(seed);
        let layers: Vec<Dense> = [(5, 7), (7, 3)]
            .iter()
            .map(|&(i, o)| Dense {
                in_dim: i,
                out_dim: o,
                w: (0..i * o).map(|_| rng.random_range(-0.5..0.5)).collect(),
                b: (0..o).map(|_| rng.random_range(-0.5..0.5)).collect(),
            })
            .collect();
        BurnMlp::from_dense_with_ids(&layers, device, 10)
    }

    /// `steps` Adam steps on a squared-output loss whose inputs change with the step.
    fn train(
        mut m: BurnMlp,
        optim: &mut ModuleOptimizer,
        steps: std::ops::Range<usize>,
    ) -> BurnMlp {
        let device = Device::flex().autodiff();
        for step in steps {
            let x: Vec<f32> = (0..4 * 5)
                .map(|i| ((i * 7 + step * 3) % 11) as f32 / 5.0 - 1.0)
                .collect();
            let x = Tensor::<2>::from_data(TensorData::new(x, [4, 5]), &device);
            let loss = m.forward(x).square().mean();
            let grads = GradientsParams::from_grads(loss.backward(), &m);
            m = optim.step(1e-2, m, grads);
        }
        m
    }

    fn weights(m: &BurnMlp) -> Vec<f32> {
        m.to_dense()
            .expect("read weights")
            .into_iter()
            .flat_map(|d| d.w.into_iter().chain(d.b))
            .collect()
    }

    #[test]
    fn fused_adam_gives_burns_adam_bits_and_reads_its_records() {
        let device = Device::flex().autodiff();
        let burn_adam = || AdamConfig::new().with_epsilon(1e-8).init();
        let mut reference = burn_adam();
        let expected = train(model(1, &device), &mut reference, 0..6);

        let mut fused = FusedAdam::module_optimizer(1e-8);
        let got = train(model(1, &device), &mut fused, 0..6);
        assert_eq!(
            weights(&got),
            weights(&expected),
            "same arithmetic, same bits"
        );

        // A record saved by burn's Adam goes on in the fused one, and back.
        let mut reference = burn_adam();
        let half = train(model(1, &device), &mut reference, 0..3);
        let bytes = reference.into_bytes().expect("save");
        let mut fused = FusedAdam::module_optimizer(1e-8)
            .from_bytes(bytes)
            .expect("load");
        let resumed = train(half, &mut fused, 3..6);
        assert_eq!(weights(&resumed), weights(&expected));
        let mut fused = FusedAdam::module_optimizer(1e-8);
        let half = train(model(1, &device), &mut fused, 0..3);
        let bytes = fused.into_bytes().expect("save");
        let mut reference = burn_adam().from_bytes(bytes).expect("load");
        assert_eq!(
            weights(&train(half, &mut reference, 3..6)),
            weights(&expected)
        );
    }

    #[test]
    fn the_cpu_takes_the_fused_path() {
        use burn::optim::Optimizer;
        // A gradient of 1e-38 makes a subnormal first moment (1e-39): burn's Adam keeps it,
        // the fused loop flushes it, so a zero shows that the fused path ran.
        let device = Device::flex();
        let t = |v: f32| Tensor::<1>::from_data(TensorData::new(vec![v], [1]), &device);
        let (_, state) = FusedAdam::new(1e-8).step(1e-3, t(1.0), t(1e-38), None);
        let m = state.expect("a state").momentum.moment_1.into_data();
        assert_eq!(m.as_slice::<f32>().expect("f32"), &[0.0]);
        let (_, state) = AdamConfig::new().build().step(1e-3, t(1.0), t(1e-38), None);
        let m = state.expect("a state").momentum.moment_1.into_data();
        assert!(m.as_slice::<f32>().expect("f32")[0] > 0.0);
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

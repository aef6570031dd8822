//! [`BurnMlp`], the burn twin of [`Net`](crate::Net)'s layers: [`Net::fit`](crate::Net::fit)'s
//! training on devices other than the CPU (burn's autodiff and Adam), and the reference the
//! tests check the kernel's passes against.

use burn::module::{Module, Param, ParamId};
use burn::nn::Linear;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData, activation};

use crate::NnError;
use crate::kernel::LayerGrad;
use crate::mlp::{Activation, Dense};

/// A `[rows, cols]` tensor of row-major `v` on `device`.
pub fn tensor2(v: Vec<f32>, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v, [rows, cols]), device)
}

/// The burn twin of [`Net`]'s layers.
#[derive(Module, Debug)]
pub struct BurnMlp {
    layers: Vec<Linear>,
    #[module(skip)]
    activation: Activation,
}

impl BurnMlp {
    /// These layers on `device`, each parameter with an id of its own that burn keys
    /// gradients and optimizer state by ([`BurnMlp::layer_grads`] reads them back).
    pub fn from_dense(layers: &[Dense], device: &Device) -> Self {
        fn param<const D: usize>(data: TensorData, device: &Device) -> Param<Tensor<D>> {
            let t = Tensor::from_data(data, device);
            let t = if device.is_autodiff() {
                t.require_grad()
            } else {
                t
            };
            Param::initialized(ParamId::new(), t)
        }
        let layers = layers
            .iter()
            .map(|l| Linear {
                weight: param(TensorData::new(l.w.clone(), [l.in_dim, l.out_dim]), device),
                bias: Some(param(TensorData::new(l.b.clone(), [l.out_dim]), device)),
            })
            .collect();
        Self {
            layers,
            activation: Activation::Relu,
        }
    }

    /// The same layers with another hidden-layer nonlinearity.
    pub fn with_activation(mut self, activation: Activation) -> Self {
        self.activation = activation;
        self
    }

    /// The layers in turn, the hidden-layer nonlinearity after each but the last.
    pub fn forward(&self, mut x: Tensor<2>) -> Tensor<2> {
        for (k, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if k + 1 < self.layers.len() {
                x = match self.activation {
                    Activation::Relu => activation::relu(x),
                    Activation::Tanh => x.tanh(),
                };
            }
        }
        x
    }

    /// No layers: a stand-in for a module taken out of its place for a moment.
    pub fn empty() -> Self {
        Self {
            layers: Vec::new(),
            activation: Activation::Relu,
        }
    }

    /// The kernel's gradients of these layers ([`crate::kernel::backward`]: `grads[k]` is
    /// layer `k`'s) filed under this module's parameter ids on `device`, for its optimizer's
    /// step; a layer without a bias takes none.
    pub fn gradients(&self, grads: &[LayerGrad], device: &Device) -> GradientsParams {
        let mut params = GradientsParams::new();
        for (l, g) in self.layers.iter().zip(grads) {
            let [i, o] = l.weight.dims();
            params.register(l.weight.id, tensor2(g.w.clone(), i, o, device));
            if let Some(b) = &l.bias {
                let bias = TensorData::new(g.b.clone(), [o]);
                params.register(b.id, Tensor::<1>::from_data(bias, device));
            }
        }
        params
    }

    /// These layers' gradients out of `grads`, layer by layer as the kernel's
    /// ([`BurnMlp::gradients`]'s inverse); a layer without a bias gets zeros there.
    pub fn layer_grads(&self, grads: &mut GradientsParams) -> Result<Vec<LayerGrad>, NnError> {
        let missing = || NnError::Backend("no gradient for a parameter of the network".into());
        self.layers
            .iter()
            .map(|l| {
                let w = grads.remove::<2>(l.weight.id).ok_or_else(missing)?;
                let b = match &l.bias {
                    Some(b) => read(grads.remove::<1>(b.id).ok_or_else(missing)?)?,
                    None => vec![0.0; l.weight.dims()[1]],
                };
                Ok(LayerGrad {
                    w: read(w.flatten::<1>(0, 1))?,
                    b,
                })
            })
            .collect()
    }

    /// The same layers, the output layer without a bias (Value-DICE's nu network; a saved
    /// copy carries a zero bias there).
    pub fn without_output_bias(mut self) -> Self {
        if let Some(last) = self.layers.last_mut() {
            last.bias = None;
        }
        self
    }

    /// The layers' weight matrices `[in, out]`, first to last.
    pub fn weights(&self) -> Vec<Tensor<2>> {
        self.layers.iter().map(|l| l.weight.val()).collect()
    }

    /// `d f(x) / dx` row by row for a ReLU network with one output, as a differentiable
    /// function of the weights: `W_0 diag(m_0) W_1 ... diag(m_{L-2}) w_{L-1}`, with the ReLU
    /// masks `m` (where a pre-activation is positive) held constant. That is what double
    /// backpropagation computes (ReLU's second derivative is zero almost everywhere); burn
    /// 0.22's autodiff has no double backward, so gradient penalties are built from this.
    /// `x` is treated as a constant.
    pub fn input_gradient(&self, x: Tensor<2>) -> Tensor<2> {
        debug_assert_eq!(self.activation, Activation::Relu);
        let last = self.layers.len() - 1;
        let rows = x.dims()[0];
        // The masks, from a forward pass that builds no graph.
        let mut masks = Vec::with_capacity(last);
        let mut h = x.detach();
        for layer in &self.layers[..last] {
            let mut pre = h.matmul(layer.weight.val().detach());
            if let Some(b) = &layer.bias {
                pre = pre + b.val().detach().unsqueeze::<2>();
            }
            masks.push(pre.clone().greater_elem(0.0).float());
            h = activation::relu(pre);
        }
        // Back from the output: g = d f / d (input of layer k).
        let mut g = Tensor::<2>::ones([rows, 1], &h.device());
        for k in (0..=last).rev() {
            g = g.matmul(self.layers[k].weight.val().transpose());
            if k > 0 {
                g = g * masks[k - 1].clone();
            }
        }
        g
    }

    pub fn to_dense(&self) -> Result<Vec<Dense>, NnError> {
        self.layers
            .iter()
            .map(|l| {
                let [in_dim, out_dim] = l.weight.dims();
                let w = read(l.weight.val())?;
                let b = match &l.bias {
                    Some(b) => read(b.val())?,
                    None => vec![0.0; out_dim],
                };
                Ok(Dense {
                    in_dim,
                    out_dim,
                    w,
                    b,
                })
            })
            .collect()
    }
}

pub fn read<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, NnError> {
    t.into_data()
        .try_into_vec::<f32>()
        .map_err(|e| NnError::Backend(format!("reading a tensor: {e:?}")))
}

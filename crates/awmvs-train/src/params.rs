//! Parameter bookkeeping the optimiser needs: stable parameter ids and global-norm clipping.

use crate::data::mix_seed;
use awmvs_net::model::AwmvsNet;
use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

/// FNV-1a of a parameter path, mixed: the canonical id of that parameter.
fn path_id(path: &[String]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for part in path {
        for b in part.bytes().chain(std::iter::once(b'.')) {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    mix_seed(&[h])
}

struct CanonicalIds {
    path: Vec<String>,
}

impl ModuleMapper for CanonicalIds {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn map_float<const D: usize>(&mut self, mut param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        param.id = ParamId::from(path_id(&self.path));
        param
    }
}

/// The network with every parameter's id derived from its path.
///
/// burn's Adam keys its state by parameter id, and ids are random per construction: a network
/// rebuilt on resume (weights from safetensors, which carry no ids) would not match the saved
/// optimiser state. Ids that depend only on the path make any two constructions agree.
pub fn with_canonical_ids(net: AwmvsNet) -> AwmvsNet {
    net.map(&mut CanonicalIds { path: Vec::new() })
}

struct SquaredNorms<'a> {
    grads: &'a GradientsParams,
    parts: Vec<Tensor<1>>,
}

impl ModuleVisitor for SquaredNorms<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            self.parts.push(g.square().sum());
        }
    }
}

struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: f32,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, g.mul_scalar(self.factor));
        }
    }
}

/// The global L2 norm of all gradients of `net` (NaN or inf if any gradient is).
pub fn grad_norm(net: &AwmvsNet, grads: &GradientsParams) -> Result<f64, awmvs_net::NetError> {
    let mut v = SquaredNorms {
        grads,
        parts: Vec::new(),
    };
    net.visit(&mut v);
    if v.parts.is_empty() {
        return Ok(0.0);
    }
    let total = Tensor::cat(v.parts, 0).sum();
    let host = total
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| awmvs_net::NetError::Readback(format!("{e:?}")))?;
    Ok(f64::from(host.first().copied().unwrap_or(f32::NAN)).sqrt())
}

/// Scales all gradients so that their global norm is at most `max_norm` (PyTorch's
/// `clip_grad_norm_`, coefficient `max_norm / (norm + 1e-6)`), given the current `norm`.
/// burn's own `GradientClipping::Norm` clips each tensor separately, which is not the same.
pub fn clip_global_norm(net: &AwmvsNet, grads: &mut GradientsParams, norm: f64, max_norm: f64) {
    if max_norm > 0.0 && norm > max_norm {
        let factor = (max_norm / (norm + 1e-6)) as f32;
        net.visit(&mut Scale { grads, factor });
    }
}

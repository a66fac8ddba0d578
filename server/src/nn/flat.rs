//! Named parameters packed into one contiguous buffer.
//!
//! Each parameter's data becomes a view of one flat tensor, so a whole network
//! can be updated elementwise (an optimiser step, Polyak averaging, weight
//! clipping) by a handful of kernels instead of a few per parameter. The small
//! batches of SAC and of the IRL critic spend more time dispatching kernels than
//! computing them, so this is where their per-update overhead goes.
//!
//! The parameters keep their identity: the `VarStore` and every layer holding a
//! handle to them see the packed storage, and in-place writes through any of
//! them (checkpoint restores, `copy_`) land in the buffer.

use tch::Tensor;

/// Where one parameter lives in the buffer.
#[derive(Debug, Clone, PartialEq)]
pub struct Slot {
    pub name: String,
    pub offset: i64,
    pub shape: Vec<i64>,
}

impl Slot {
    fn numel(&self) -> i64 {
        self.shape.iter().product()
    }

    /// This slot's part of a buffer laid out like the one it came from.
    pub fn view_of(&self, flat: &Tensor) -> Tensor {
        flat.narrow(0, self.offset, self.numel()).view(self.shape.as_slice())
    }
}

pub struct FlatParams {
    /// Sorted by name, so two stores with the same variables get the same layout.
    slots: Vec<Slot>,
    params: Vec<Tensor>,
    data: Tensor,
    /// The parameters' gradients as views of one buffer; bound after the first
    /// backward pass has given every parameter a gradient (see [`Self::grad`]).
    grad: Option<Tensor>,
}

impl FlatParams {
    /// Packs `params` (all of one kind and device) into one buffer. An empty
    /// list gives an empty buffer.
    pub fn pack(params: impl IntoIterator<Item = (String, Tensor)>) -> Self {
        let mut params: Vec<(String, Tensor)> = params.into_iter().collect();
        params.sort_by(|a, b| a.0.cmp(&b.0));
        let mut offset = 0;
        let slots: Vec<Slot> = params
            .iter()
            .map(|(name, t)| {
                let slot = Slot { name: name.clone(), offset, shape: t.size() };
                offset += slot.numel();
                slot
            })
            .collect();
        let data = if params.is_empty() {
            Tensor::zeros([0], (tch::Kind::Float, tch::Device::Cpu))
        } else {
            tch::no_grad(|| Tensor::cat(&params.iter().map(|(_, p)| p.detach().reshape([-1])).collect::<Vec<_>>(), 0))
        };
        let params: Vec<Tensor> = params.into_iter().map(|(_, t)| t).collect();
        for (slot, p) in slots.iter().zip(&params) {
            let mut p = p.shallow_clone();
            p.set_data(&slot.view_of(&data));
        }
        Self { slots, params, data, grad: None }
    }

    /// All parameters, as one flat tensor that aliases them.
    pub fn data(&self) -> &Tensor {
        &self.data
    }

    pub fn slots(&self) -> &[Slot] {
        &self.slots
    }

    pub fn params(&self) -> &[Tensor] {
        &self.params
    }

    /// Zeroes every gradient (in place, so bound gradients stay bound).
    pub fn zero_grad(&mut self) {
        match &mut self.grad {
            Some(g) => {
                let _ = g.zero_();
            }
            None => self.params.iter_mut().for_each(Tensor::zero_grad),
        }
    }

    /// The gradients as one flat tensor, or `None` while some parameter has none
    /// (PyTorch's optimisers skip such parameters; see `optim`).
    ///
    /// The first call on which every parameter has a gradient rebinds each
    /// gradient to a view of one buffer. Later backward passes accumulate into
    /// the existing gradients in place, so they fill the buffer directly.
    pub fn grad(&mut self) -> Option<&Tensor> {
        if self.grad.is_none() {
            let grads: Vec<Tensor> = self.params.iter().map(Tensor::grad).collect();
            if grads.is_empty() || grads.iter().any(|g| !g.defined()) {
                return None;
            }
            let flat = Tensor::cat(&grads.iter().map(|g| g.reshape([-1])).collect::<Vec<_>>(), 0);
            for (slot, mut g) in self.slots.iter().zip(grads) {
                g.set_data(&slot.view_of(&flat));
            }
            self.grad = Some(flat);
        }
        self.grad.as_ref()
    }

    /// Whether `other` holds variables of the same names and shapes, in the same layout.
    pub fn same_layout(&self, other: &FlatParams) -> bool {
        self.slots == other.slots
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{nn, Device, Kind};

    #[test]
    fn packing_keeps_values_and_aliases_the_store() {
        let vs = nn::VarStore::new(Device::Cpu);
        let lin = nn::linear(vs.root() / "b", 3, 2, Default::default());
        let _ = vs.root().var("a", &[4], nn::Init::Const(2.0));
        let before = lin.ws.copy();
        let flat = FlatParams::pack(vs.variables());
        let names: Vec<_> = flat.slots().iter().map(|s| (s.name.as_str(), s.offset)).collect();
        assert_eq!(names, [("a", 0), ("b.bias", 4), ("b.weight", 6)]);
        assert_eq!(flat.data().size(), [12]);
        assert!(lin.ws.allclose(&before, 0.0, 0.0, false));
        // A write through the flat buffer reaches the layer, and one through the store reaches the buffer.
        tch::no_grad(|| {
            let _ = flat.data().shallow_clone().narrow(0, 6, 6).fill_(5.0);
            let _ = vs.variables()["a"].shallow_clone().fill_(-1.0);
        });
        assert_eq!(f64::try_from(lin.ws.sum(Kind::Float)).unwrap(), 30.0);
        assert_eq!(f64::try_from(flat.data().narrow(0, 0, 4).sum(Kind::Float)).unwrap(), -4.0);
    }

    #[test]
    fn gradients_accumulate_into_one_buffer_after_binding() {
        let vs = nn::VarStore::new(Device::Cpu);
        let lin = nn::linear(vs.root(), 2, 1, Default::default());
        let mut flat = FlatParams::pack(vs.variables());
        assert!(flat.grad().is_none(), "no gradient before the first backward pass");
        let x = Tensor::from_slice(&[1.0f32, 2.0]).view([1, 2]);
        for scale in [1.0, 3.0] {
            flat.zero_grad();
            (x.apply(&lin) * scale).sum(Kind::Float).backward();
            // d/db = scale, d/dw = scale · x.
            let g = Vec::<f32>::try_from(flat.grad().unwrap()).unwrap();
            assert_eq!(g, [scale as f32, scale as f32, 2.0 * scale as f32]);
        }
    }
}

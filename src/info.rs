//! `scve info`: a network's parameter count and the work of one training step, measured
//! from its definition by running the step with convolutions counting instead of computing.

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::Graph;
use models::{Ctx, Kind, Network, Preset};

/// A network's size and cost.
#[derive(Clone, Debug)]
pub struct Info {
    pub parameters: usize,
    pub buffers: usize,
    /// Convolution multiply-adds of the train-mode forward pass (loss included).
    pub forward_macs: u64,
    /// Convolution multiply-adds of the backward pass.
    pub backward_macs: u64,
}

impl Info {
    /// FLOPs (2 per multiply-add) of a whole training step.
    pub fn step_flops(&self) -> f64 {
        2.0 * (self.forward_macs + self.backward_macs) as f64
    }
}

/// Measures `kind` at `preset` on a `batch x 3 x h x w` pair; an error where the network
/// does not take that size.
pub fn measure(kind: Kind, preset: &Preset, maxdisp: usize, h: usize, w: usize, batch: usize) -> Result<Info, String> {
    let (net, mut store) = Network::new::<f32>(kind, preset, maxdisp, 0);
    net.check_input(batch, h, w, true)?;
    let parameters = store.num_parameters();
    let buffers = store.entries().count() - store.param_names().len();
    let g = Graph::<f32>::new();
    let image = || g.constant(ArrayD::zeros(IxDyn(&[batch, 3, h, w])));
    let ((), forward_macs, loss) = {
        let mut c = Ctx::new(&g, &mut store, true);
        let (loss, macs) = ops::count_macs(|| {
            if kind == Kind::SpixelNet {
                return net.spixel_q(&mut c, &image()).sum_all();
            }
            let left = image();
            let out = net.forward(&mut c, &left, &image());
            let cfg = trainer::step::default_head(kind, maxdisp);
            let dgt = ArrayD::from_elem(IxDyn(&[batch, h, w]), maxdisp as f32 / 2.0);
            trainer::step::network_loss(&cfg, &out, &left, &dgt, None).total
        });
        ((), macs, loss)
    };
    let (_, backward_macs) = ops::count_macs(|| loss.backward());
    Ok(Info { parameters, buffers, forward_macs, backward_macs })
}

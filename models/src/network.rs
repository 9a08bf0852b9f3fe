//! One handle over the five networks: build (with the published initialisation), run, and
//! the facts the command line needs (kind names, which loss terms apply).

use std::fmt;
use std::str::FromStr;

use autograd::{Float, ParamStore, Var};

use crate::ctx::Ctx;
use crate::gwcnet::GwcNet;
use crate::init;
use crate::preset::Preset;
use crate::scve::Scve;
use crate::spixelnet::SpixelNet;

/// The network kinds, by their command-line names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kind {
    GwcNetG,
    GwcNetGc,
    SpixelNet,
    Scve,
    GwcNetGcTh,
}

impl Kind {
    pub const ALL: [Kind; 5] = [Kind::GwcNetG, Kind::GwcNetGc, Kind::SpixelNet, Kind::Scve, Kind::GwcNetGcTh];

    pub fn name(self) -> &'static str {
        match self {
            Kind::GwcNetG => "gwcnet-g",
            Kind::GwcNetGc => "gwcnet-gc",
            Kind::SpixelNet => "spixelnet",
            Kind::Scve => "scve",
            Kind::GwcNetGcTh => "gwcnet-gc-th",
        }
    }

    /// Whether the network has the superpixel branch (and so the training head's terms).
    pub fn has_superpixels(self) -> bool {
        matches!(self, Kind::Scve | Kind::GwcNetGcTh)
    }

    /// Whether it is a stereo network (takes a pair and a maxdisp).
    pub fn is_stereo(self) -> bool {
        self != Kind::SpixelNet
    }
}

impl FromStr for Kind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Kind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| format!("unknown model '{s}' (known: {})", Kind::ALL.map(|k| k.name()).join(", ")))
    }
}

impl fmt::Display for Kind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A built network.
pub enum Network {
    Gwc { net: GwcNet, kind: Kind },
    Spixel(SpixelNet),
    Scve { net: Scve, kind: Kind },
}

/// A stereo network's outputs (see [`crate::scve::ScveOut`]); `prob`, `conf` and `q` are
/// empty or `None` where a network has no such output.
pub struct Outputs<T: Float> {
    pub disp: Vec<Var<T>>,
    pub prob: Vec<Var<T>>,
    pub conf: Vec<Var<T>>,
    /// The confidences' logits.
    pub conf_logit: Vec<Var<T>>,
    pub q: Option<Var<T>>,
    /// Logits of each stage `[B, D, H, W]` (regressed by top-k in SCVE, soft-argmin in GwcNet).
    pub logits: Vec<Var<T>>,
}

impl Network {
    /// Builds `kind` at `preset` and registers its parameters, initialised from `seed` as
    /// the published code does (maxdisp is ignored by SpixelNet).
    pub fn new<T: Float>(kind: Kind, preset: &Preset, maxdisp: usize, seed: u64) -> (Network, ParamStore<T>) {
        let mut store = ParamStore::new();
        let mut rng = init::rng(seed);
        let net = match kind {
            Kind::GwcNetG | Kind::GwcNetGc => {
                Network::Gwc { net: GwcNet::new(&mut store, &mut rng, preset, maxdisp, kind == Kind::GwcNetGc), kind }
            }
            Kind::SpixelNet => Network::Spixel(SpixelNet::new(&mut store, &mut rng, "", preset.spixel)),
            Kind::Scve | Kind::GwcNetGcTh => {
                Network::Scve { net: Scve::new(&mut store, &mut rng, preset, maxdisp, kind == Kind::Scve), kind }
            }
        };
        (net, store)
    }

    pub fn kind(&self) -> Kind {
        match self {
            Network::Gwc { kind, .. } | Network::Scve { kind, .. } => *kind,
            Network::Spixel(_) => Kind::SpixelNet,
        }
    }

    /// Runs a stereo network: 4 disparity stages in train mode, the last in eval. GwcNet-G/GC
    /// regress by soft-argmin, SCVE and GwcNet-GC-TH by top-k. Panics for SpixelNet.
    pub fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, left: &Var<T>, right: &Var<T>) -> Outputs<T> {
        let s = left.shape();
        assert!(
            s.len() == 4 && s[1] == 3 && right.shape() == s && s[2] % 16 == 0 && s[3] % 16 == 0,
            "network: left {s:?} and right {:?} must be equal [B, 3, H, W] with H, W multiples of 16",
            right.shape()
        );
        match self {
            Network::Gwc { net, .. } => {
                let (h, w) = (s[2], s[3]);
                let vol = net.volume(c, left, right);
                let stages = net.aggregate(c, &vol);
                let which: Vec<usize> = if c.train { (0..4).collect() } else { vec![3] };
                let logits: Vec<Var<T>> = which.into_iter().map(|i| net.logits(c, i, &stages[i], h, w)).collect();
                let disp = logits.iter().map(|l| ops::disparity_regression(&l.softmax(1))).collect();
                Outputs { disp, prob: Vec::new(), conf: Vec::new(), conf_logit: Vec::new(), q: None, logits }
            }
            Network::Scve { net, .. } => {
                let o = net.forward(c, left, right);
                Outputs {
                    disp: o.disp,
                    prob: o.prob,
                    conf: o.conf,
                    conf_logit: o.conf_logit,
                    q: Some(o.q),
                    logits: o.logits,
                }
            }
            Network::Spixel(_) => panic!("network: spixelnet is not a stereo network; use spixel_q"),
        }
    }

    /// SpixelNet's association `q [B, 9, H, W]` (SpixelNet only).
    pub fn spixel_q<T: Float>(&self, c: &mut Ctx<'_, T>, image: &Var<T>) -> Var<T> {
        match self {
            Network::Spixel(net) => net.forward(c, image).q,
            _ => panic!("network: spixel_q is for spixelnet"),
        }
    }
}

//! The registry of networks: each stereo network is a [`CostNet`] and a choice of head,
//! written as one line of the `networks!` table below. From it come the command-line names,
//! the build (with the published initialisation) and the forward pass.

use std::fmt;
use std::str::FromStr;

use crate::StereoOutputs;
use autograd::{Float, ParamStore, Var};
use rand_chacha::ChaCha8Rng;

use crate::ctx::Ctx;
use crate::gwcnet::GwcNet;
use crate::head::TrainingHead;
use crate::init;
use crate::msnet::MsNet2D;
use crate::pcwnet::PcwNet;
use crate::preset::Preset;
use crate::psmnet::PsmNet;
use crate::spixelnet::SpixelNet;
use crate::stereo::{check_multiple_of_16, regress, CostNet, StereoModel};

/// What a stereo network carries after its cost logits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HeadKind {
    /// Soft-argmin regression and the regression loss only.
    None,
    /// The training head (superpixel branch, confidence heads, top-k regression).
    Head,
    /// The training head and SGCE (the head's guide excites every aggregation output).
    HeadSgce,
}

/// Declares the stereo networks: `Variant "cli-name": CostNetType::constructor, head;`.
/// The constructor takes `(store, rng, preset, maxdisp)`.
macro_rules! networks {
    ($($kind:ident $name:literal: $net:ident :: $ctor:ident, $head:ident;)+) => {
        /// The network kinds, by their command-line names.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        pub enum Kind {
            /// SpixelFCN's superpixel network alone (not a stereo network).
            SpixelNet,
            $($kind,)+
        }

        impl Kind {
            pub const ALL: &'static [Kind] = &[Kind::SpixelNet, $(Kind::$kind,)+];

            pub fn name(self) -> &'static str {
                match self {
                    Kind::SpixelNet => "spixelnet",
                    $(Kind::$kind => $name,)+
                }
            }

            /// maxdisp must be a positive multiple of this ([`CostNet::MAXDISP_MULTIPLE`]).
            pub fn maxdisp_multiple(self) -> usize {
                match self {
                    Kind::SpixelNet => 16,
                    $(Kind::$kind => <$net as CostNet>::MAXDISP_MULTIPLE,)+
                }
            }

            /// Whether `--act` applies ([`CostNet::CHOOSES_ACT`]).
            pub fn chooses_act(self) -> bool {
                match self {
                    Kind::SpixelNet => false,
                    $(Kind::$kind => <$net as CostNet>::CHOOSES_ACT,)+
                }
            }

            /// What the network carries after its logits (`None` for SpixelNet).
            pub fn head(self) -> Option<HeadKind> {
                match self {
                    Kind::SpixelNet => None,
                    $(Kind::$kind => Some(HeadKind::$head),)+
                }
            }
        }

        /// The cost network of each stereo kind.
        enum Body {
            $($kind($net),)+
        }

        impl Body {
            fn build<T: Float>(kind: Kind, store: &mut ParamStore<T>, rng: &mut ChaCha8Rng, p: &Preset, maxdisp: usize) -> Body {
                match kind {
                    Kind::SpixelNet => unreachable!("spixelnet has no cost network"),
                    $(Kind::$kind => Body::$kind($net::$ctor(store, rng, p, maxdisp)),)+
                }
            }

            fn visit<V: Visit>(&self, v: V) -> V::Out {
                match self {
                    $(Body::$kind(n) => v.visit(n),)+
                }
            }
        }
    };
}

networks! {
    GwcNetG    "gwcnet-g":     GwcNet::g,   None;
    GwcNetGc   "gwcnet-gc":    GwcNet::gc,  None;
    GwcNetGcTh "gwcnet-gc-th": GwcNet::gc,  Head;
    Scve       "scve":         GwcNet::gc,  HeadSgce;
    PsmNet     "psmnet":       PsmNet::new, None;
    PsmNetTh   "psmnet-th":    PsmNet::new, Head;
    MsNet2D    "msnet2d":      MsNet2D::new, None;
    MsNet2DTh  "msnet2d-th":   MsNet2D::new, Head;
    PcwNet     "pcwnet":       PcwNet::build, None;
    PcwNetTh   "pcwnet-th":    PcwNet::build, Head;
}

/// A computation over whichever cost network a [`Network`] holds (generic methods keep
/// [`CostNet`] from being a trait object, so each call is a small visitor).
trait Visit {
    type Out;
    fn visit<N: CostNet>(self, net: &N) -> Self::Out;
}

struct BuildHead<'s, T: Float> {
    store: &'s mut ParamStore<T>,
    rng: &'s mut ChaCha8Rng,
    preset: &'s Preset,
    sgce: bool,
}

impl<T: Float> Visit for BuildHead<'_, T> {
    type Out = TrainingHead;
    fn visit<N: CostNet>(self, net: &N) -> TrainingHead {
        TrainingHead::new(self.store, self.rng, self.preset, net, self.sgce)
    }
}

struct Forward<'c, 'a, 'v, T: Float> {
    c: &'c mut Ctx<'a, T>,
    left: &'v Var<T>,
    right: &'v Var<T>,
    head: Option<&'v TrainingHead>,
}

impl<T: Float> Visit for Forward<'_, '_, '_, T> {
    type Out = StereoOutputs<T>;
    fn visit<N: CostNet>(self, net: &N) -> StereoOutputs<T> {
        match self.head {
            Some(h) => h.forward(net, self.c, self.left, self.right),
            None => regress(net, self.c, self.left, self.right),
        }
    }
}

struct CheckInput {
    batch: usize,
    h: usize,
    w: usize,
    train: bool,
}

impl Visit for CheckInput {
    type Out = Result<(), String>;
    fn visit<N: CostNet>(self, net: &N) -> Result<(), String> {
        net.check_input(self.batch, self.h, self.w, self.train)
    }
}

struct PadRule;

impl Visit for PadRule {
    type Out = (usize, usize);
    fn visit<N: CostNet>(self, net: &N) -> (usize, usize) {
        (net.input_multiple(), net.min_width())
    }
}

struct StageWeights;

impl Visit for StageWeights {
    type Out = Vec<f64>;
    fn visit<N: CostNet>(self, net: &N) -> Vec<f64> {
        net.stage_weights()
    }
}

impl Kind {
    /// Whether the network has the superpixel branch (and so the training head's terms).
    pub fn has_superpixels(self) -> bool {
        matches!(self.head(), Some(HeadKind::Head | HeadKind::HeadSgce))
    }

    /// Whether the network can be built with `maxdisp`, with an error naming the rule:
    /// a positive multiple of [`Kind::maxdisp_multiple`] (16; 32 for PCW-Net).
    pub fn check_maxdisp(self, maxdisp: usize) -> Result<(), String> {
        let step = self.maxdisp_multiple();
        if self.is_stereo() && (maxdisp == 0 || !maxdisp.is_multiple_of(step)) {
            return Err(format!("{self}: maxdisp {maxdisp} is not a positive multiple of {step}"));
        }
        Ok(())
    }

    /// The smallest maxdisp [`Kind::check_maxdisp`] accepts.
    pub fn min_maxdisp(self) -> usize {
        self.maxdisp_multiple()
    }

    /// Whether it is a stereo network (takes a pair and a maxdisp).
    pub fn is_stereo(self) -> bool {
        self.head().is_some()
    }

    /// The command-line names, comma-separated.
    pub fn names() -> String {
        Kind::ALL.iter().map(|k| k.name()).collect::<Vec<_>>().join(", ")
    }

    /// The stereo networks' command-line names, comma-separated (help texts are made from
    /// this table, so a new network appears in them by itself).
    pub fn stereo_names() -> String {
        Kind::ALL.iter().filter(|k| k.is_stereo()).map(|k| k.name()).collect::<Vec<_>>().join(", ")
    }
}

impl FromStr for Kind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Kind::ALL
            .iter()
            .copied()
            .find(|k| k.name() == s)
            .ok_or_else(|| format!("unknown model '{s}' (known: {})", Kind::names()))
    }
}

impl fmt::Display for Kind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A built network: SpixelNet, or a stereo network's cost network and, where its kind has
/// one, the training head.
pub struct Network(Inner);

enum Inner {
    Spixel(SpixelNet),
    Stereo { kind: Kind, body: Box<Body>, head: Option<TrainingHead> },
}

impl Network {
    /// Builds `kind` at `preset` and registers its parameters, initialised from `seed` as
    /// the published code does (maxdisp is ignored by SpixelNet): the cost network first,
    /// then the head.
    pub fn new<T: Float>(kind: Kind, preset: &Preset, maxdisp: usize, seed: u64) -> (Network, ParamStore<T>) {
        let mut store = ParamStore::new();
        let mut rng = init::rng(seed);
        let Some(head_kind) = kind.head() else {
            return (Network(Inner::Spixel(SpixelNet::new(&mut store, &mut rng, "", preset.spixel))), store);
        };
        let body = Body::build(kind, &mut store, &mut rng, preset, maxdisp);
        let head = (head_kind != HeadKind::None).then(|| {
            let sgce = head_kind == HeadKind::HeadSgce;
            body.visit(BuildHead { store: &mut store, rng: &mut rng, preset, sgce })
        });
        (Network(Inner::Stereo { kind, body: Box::new(body), head }), store)
    }

    pub fn kind(&self) -> Kind {
        match &self.0 {
            Inner::Stereo { kind, .. } => *kind,
            Inner::Spixel(_) => Kind::SpixelNet,
        }
    }

    /// The training head, for networks that carry one.
    /// The training head, for the networks that have one.
    pub fn head(&self) -> Option<&TrainingHead> {
        match &self.0 {
            Inner::Stereo { head, .. } => head.as_ref(),
            Inner::Spixel(_) => None,
        }
    }

    pub fn head_mut(&mut self) -> Option<&mut TrainingHead> {
        match &mut self.0 {
            Inner::Stereo { head, .. } => head.as_mut(),
            Inner::Spixel(_) => None,
        }
    }

    /// Whether a `batch x 3 x h x w` input is valid for this network in this mode, with an
    /// error naming the size and the rule.
    pub fn check_input(&self, batch: usize, h: usize, w: usize, train: bool) -> Result<(), String> {
        match &self.0 {
            Inner::Stereo { kind, body, .. } => {
                body.visit(CheckInput { batch, h, w, train }).map_err(|e| format!("{kind}: {e}"))
            }
            Inner::Spixel(_) => check_multiple_of_16(h, w).map_err(|e| format!("spixelnet: {e}")),
        }
    }

    /// How an arbitrary input is padded for this network: sides to a multiple of `.0`,
    /// the width to at least `.1` (16 and 0 but for PCW-Net's 32 and MSNet2D's volume width).
    pub fn pad_rule(&self) -> (usize, usize) {
        match &self.0 {
            Inner::Stereo { body, .. } => body.visit(PadRule),
            Inner::Spixel(_) => (16, 0),
        }
    }

    /// Weights of the train-mode stages in a multi-stage loss (empty for SpixelNet).
    pub fn stage_weights(&self) -> Vec<f64> {
        match &self.0 {
            Inner::Stereo { body, .. } => body.visit(StageWeights),
            Inner::Spixel(_) => Vec::new(),
        }
    }

    /// Runs a stereo network: every stage in train mode, the last in eval; soft-argmin
    /// without the head, top-k with it. Panics for SpixelNet and for inputs
    /// [`Network::check_input`] rejects.
    pub fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, left: &Var<T>, right: &Var<T>) -> StereoOutputs<T> {
        let s = left.shape();
        assert!(
            s.len() == 4 && s[1] == 3 && right.shape() == s,
            "network: left {s:?} and right {:?} must be equal [B, 3, H, W]",
            right.shape()
        );
        if let Err(e) = self.check_input(s[0], s[2], s[3], c.train) {
            panic!("{e}");
        }
        match &self.0 {
            Inner::Stereo { body, head, .. } => body.visit(Forward { c, left, right, head: head.as_ref() }),
            Inner::Spixel(_) => panic!("network: spixelnet is not a stereo network; use spixel_q"),
        }
    }

    /// SpixelNet's association `q [B, 9, H, W]` (SpixelNet only).
    pub fn spixel_q<T: Float>(&self, c: &mut Ctx<'_, T>, image: &Var<T>) -> Var<T> {
        match &self.0 {
            Inner::Spixel(net) => net.forward(c, image).q,
            Inner::Stereo { kind, .. } => panic!("network: spixel_q is for spixelnet, not {kind}"),
        }
    }
}

impl StereoModel for Network {
    fn forward<T: Float>(&self, c: &mut Ctx<'_, T>, left: &Var<T>, right: &Var<T>) -> StereoOutputs<T> {
        Network::forward(self, c, left, right)
    }
}

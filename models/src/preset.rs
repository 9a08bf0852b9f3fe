//! Network sizes. `official` is the published network; `small` and `tiny` keep every
//! layer and name but fewer channels and blocks, for training on a CPU. PSMNet's pyramid
//! pools shrink with them (official 64/32/16/8, small and tiny 8/4/2/1 on the 1/4 map), so
//! that every pool yields at least 2x2 values where the presets are used (small at its
//! default 64x128 crops: 2x4; tiny at the gradcheck's 64x64: 2x2); the smallest input is
//! 256x256 official, 32x32 small and tiny.

use std::fmt;
use std::str::FromStr;

/// Channel and block counts of a network.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Preset {
    pub name: &'static str,
    /// Channels of `firstconv` and `layer1`.
    pub first: usize,
    /// Planes of `layer2`, `layer3`, `layer4`.
    pub planes: [usize; 3],
    /// BasicBlocks in `layer1..4`.
    pub blocks: [usize; 4],
    /// Correlation groups of the gwc volume (divides `planes` summed).
    pub groups: usize,
    /// Channels of the concatenation features (GC variants).
    pub concat: usize,
    /// Middle channels of `lastconv`.
    pub lastconv: usize,
    /// Base channels of the 3-D aggregation (`dres*`, hourglasses, `classif*`).
    pub c3d: usize,
    /// SpixelNet widths of its five levels.
    pub spixel: [usize; 5],
    /// PSMNet: kernels of the four average pools of its spatial pyramid (`branch1..4`), on
    /// the 1/4 map; the largest sets the smallest input.
    pub pools: [usize; 4],
    /// PSMNet: channels of each pyramid branch.
    pub spp: usize,
    /// PSMNet: channels of the features (the concatenation volume has twice as many).
    pub psm_features: usize,
    /// MobileStereoNet-2D's own sizes (its trunk takes `first`, `planes` and `blocks`).
    pub msnet: MobileSizes,
    /// PCW-Net's own sizes (its trunk is GwcNet's; its volumes take `groups` and `concat`,
    /// its aggregation `c3d`).
    pub pcw: PcwSizes,
    /// PCW-Net's activation where not its default (Mish); `None` in every named preset.
    pub act: Option<crate::layers::Act>,
}

/// PCW-Net's sizes beyond GwcNet's trunk.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PcwSizes {
    /// Widths of `layer5`, `layer7`, `layer9` (1/8, 1/16, 1/32), each of `deep_blocks`
    /// residual blocks.
    pub deep: [usize; 3],
    pub deep_blocks: usize,
    /// Channels of the correlation features of every scale (`layer11`, `gw2..4`; divisible by
    /// `groups`), also their heads' hidden width.
    pub gw: usize,
    /// Hidden width of the concatenation heads (`lastconv`, `concat2..4`).
    pub cat_mid: usize,
    /// `layer_refine`: hidden and output channels (the refinement features `F`).
    pub refine_feat: [usize; 2],
    /// `refinenet3`: the width of `conv1..4`, then the outputs of `conv5`, `conv6`, `conv7`.
    pub refine: [usize; 4],
    /// Half width of the refinement's correlation window (`2 r + 1` shifts).
    pub radius: usize,
}

/// MobileStereoNet-2D's sizes beyond the shared trunk.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MobileSizes {
    /// `preconv11`'s 1x1 convolutions from the trunk's `planes` summed: three widths, then
    /// the feature channels `F` (the interlaced pair has `2F`).
    pub preconv: [usize; 4],
    /// Disparities of the interlaced volume at 1/4, which are also the channels of the whole
    /// 2-D aggregation (official 48, whatever maxdisp is; logits are upsampled from them to
    /// maxdisp).
    pub volume: usize,
    /// Output channels of the matching network's three 3-D convolutions.
    pub match_ch: [usize; 3],
    /// Their kernels (and strides) along the interlaced channels; their product is `2F`, so
    /// that the depth ends at 1.
    pub match_depth: [usize; 3],
}

impl Preset {
    /// The published sizes.
    pub const OFFICIAL: Preset = Preset {
        name: "official",
        first: 32,
        planes: [64, 128, 128],
        blocks: [3, 16, 3, 3],
        groups: 40,
        concat: 12,
        lastconv: 128,
        c3d: 32,
        spixel: [16, 32, 64, 128, 256],
        pools: [64, 32, 16, 8],
        spp: 32,
        psm_features: 32,
        msnet: MobileSizes { preconv: [256, 128, 64, 32], volume: 48, match_ch: [16, 32, 16], match_depth: [8, 4, 2] },
        pcw: PcwSizes {
            deep: [192, 256, 512],
            deep_blocks: 3,
            gw: 320,
            cat_mid: 128,
            refine_feat: [128, 32],
            refine: [128, 96, 64, 32],
            radius: 24,
        },
        act: None,
    };
    /// About a quarter of the channels, fewer blocks.
    pub const SMALL: Preset = Preset {
        name: "small",
        first: 16,
        planes: [32, 48, 48],
        blocks: [1, 4, 1, 1],
        groups: 16,
        concat: 8,
        lastconv: 48,
        c3d: 16,
        spixel: [8, 16, 32, 48, 64],
        pools: [8, 4, 2, 1],
        spp: 8,
        psm_features: 16,
        msnet: MobileSizes { preconv: [64, 32, 32, 16], volume: 16, match_ch: [8, 16, 8], match_depth: [8, 2, 2] },
        pcw: PcwSizes {
            deep: [64, 96, 128],
            deep_blocks: 1,
            gw: 128,
            cat_mid: 48,
            refine_feat: [48, 16],
            refine: [48, 32, 24, 16],
            radius: 8,
        },
        act: None,
    };
    /// The least that keeps every layer: for tests and whole-network gradchecks.
    pub const TINY: Preset = Preset {
        name: "tiny",
        first: 4,
        planes: [8, 8, 8],
        blocks: [1, 1, 1, 1],
        groups: 4,
        concat: 2,
        lastconv: 8,
        c3d: 4,
        spixel: [2, 4, 4, 8, 8],
        pools: [8, 4, 2, 1],
        spp: 2,
        psm_features: 4,
        msnet: MobileSizes { preconv: [8, 8, 8, 4], volume: 4, match_ch: [2, 2, 2], match_depth: [2, 2, 2] },
        pcw: PcwSizes {
            deep: [8, 8, 8],
            deep_blocks: 1,
            gw: 16,
            cat_mid: 8,
            refine_feat: [8, 4],
            refine: [8, 8, 8, 4],
            radius: 2,
        },
        act: None,
    };
    /// All presets by name.
    pub const ALL: [&'static Preset; 3] = [&Self::OFFICIAL, &Self::SMALL, &Self::TINY];

    /// Channels of the gwc features (`layer2 + layer3 + layer4`).
    pub fn gwc_channels(&self) -> usize {
        self.planes.iter().sum()
    }
}

impl FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .iter()
            .find(|p| p.name == s)
            .map(|p| (*p).clone())
            .ok_or_else(|| format!("unknown preset '{s}' (known: {})", Self::ALL.map(|p| p.name).join(", ")))
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name)
    }
}

//! Stage 1 (P2P-voxel) configuration: the official fields and presets.
//!
//! Field names follow the official configs (`point_cloud_range`,
//! `voxel_size`, `grid_size`, ...) so a config serialised into a weights
//! file's metadata reads like the original.

use serde::{Deserialize, Serialize};

/// Configuration of the Stage 1 network (docs/stage1.md §2.3, §4–§6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stage1Config {
    /// Preset name, e.g. `nuscenes-car` or `lite-car`.
    pub name: String,
    /// Crop range in the reference box frame: [xmin, ymin, zmin, xmax, ymax, zmax].
    pub point_cloud_range: [f32; 6],
    /// Voxel size (x, y, z) in metres.
    pub voxel_size: [f32; 3],
    /// Sparse spatial shape [D, H, W] = [z, y, x] of the first stage.
    pub grid_size: [usize; 3],
    /// Output channels of conv_input, conv1, conv2, conv3, conv4.
    pub backbone_channels: [usize; 5],
    /// Output channels of conv_out (the BEV feature width per frame).
    pub bev_channels: usize,
    /// Output channels of the nine fuser convs (strides 1,1,1,2,1,1,2,1,1).
    pub fuser_channels: [usize; 9],
    /// Widths of the regression head's hidden layers.
    pub head_widths: [usize; 3],
    /// Hidden width of the box-aware size MLP.
    pub wlh_hidden: usize,
    /// Whether the head adds the box-size embedding (all but pedestrian).
    pub box_aware: bool,
    /// Regress a yaw offset too (false in every official config).
    pub use_rot: bool,
}

/// Strides of the nine fuser convs.
pub const FUSER_STRIDES: [usize; 9] = [1, 1, 1, 2, 1, 1, 2, 1, 1];

/// Eval-mode batch-norm epsilon used everywhere in Stage 1.
pub const BN_EPS: f64 = 1e-3;

const CAR_RANGE: [f32; 6] = [-4.8, -4.8, -1.5, 4.8, 4.8, 1.5];
const PED_RANGE: [f32; 6] = [-1.92, -1.92, -1.5, 1.92, 1.92, 1.5];
const BIG_RANGE: [f32; 6] = [-9.6, -9.6, -3.0, 9.6, 9.6, 3.0];

impl Stage1Config {
    fn full(name: &str, range: [f32; 6], voxel: [f32; 3], box_aware: bool) -> Self {
        Self {
            name: name.to_string(),
            point_cloud_range: range,
            voxel_size: voxel,
            grid_size: [21, 128, 128],
            backbone_channels: [16, 16, 32, 64, 128],
            bev_channels: 128,
            fuser_channels: [256, 256, 256, 512, 512, 512, 1024, 1024, 1024],
            head_widths: [512, 256, 128],
            wlh_hidden: 128,
            box_aware,
            use_rot: false,
        }
    }

    /// The official preset for a category name: `nuscenes-car`,
    /// `nuscenes-pedestrian`, `nuscenes-truck`, `nuscenes-trailer`,
    /// `nuscenes-bus`, `kitti-car`, or a lite variant: `lite-<category>`
    /// of a nuScenes preset, or `lite-kitti-car`.
    pub fn preset(name: &str) -> Option<Self> {
        if let Some(rest) = name.strip_prefix("lite-") {
            let full = if rest.starts_with("kitti-") {
                rest.to_string()
            } else {
                format!("nuscenes-{rest}")
            };
            return Self::preset(&full).map(|c| c.lite(name));
        }
        let c = match name {
            "nuscenes-car" => Self::full(name, CAR_RANGE, [0.075, 0.075, 0.15], true),
            "nuscenes-pedestrian" => Self::full(name, PED_RANGE, [0.03, 0.03, 0.15], false),
            "nuscenes-truck" | "nuscenes-trailer" | "nuscenes-bus" => {
                Self::full(name, BIG_RANGE, [0.15, 0.15, 0.3], true)
            }
            "kitti-car" => Self::full(name, CAR_RANGE, [0.075, 0.075, 0.15], true),
            _ => return None,
        };
        Some(c)
    }

    /// Every preset name [`Stage1Config::preset`] accepts.
    pub const PRESETS: [&'static str; 12] = [
        "nuscenes-car",
        "nuscenes-pedestrian",
        "nuscenes-truck",
        "nuscenes-trailer",
        "nuscenes-bus",
        "kitti-car",
        "lite-car",
        "lite-pedestrian",
        "lite-truck",
        "lite-trailer",
        "lite-bus",
        "lite-kitti-car",
    ];

    /// The lite variant: the same layers and parameter names, narrower.
    ///
    /// Backbone [8, 8, 16, 32, 32] (stage 4, which holds a third of the
    /// backbone's work, is cut 4× in width, i.e. 16× in MACs), BEV width 64
    /// and a fuser at a quarter of the official widths (16× fewer MACs).
    /// Together about 1/11 of the full model's multiply-accumulates on the
    /// reference car scene (docs/stage1.md §9; see [`Stage1Config::macs_reference_scene`]).
    fn lite(mut self, name: &str) -> Self {
        self.name = name.to_string();
        self.backbone_channels = [8, 8, 16, 32, 32];
        self.bev_channels = 64;
        self.fuser_channels = [64, 64, 64, 128, 128, 128, 256, 256, 256];
        self.head_widths = [128, 64, 32];
        self.wlh_hidden = 32;
        self
    }

    /// Grid shape [D, H, W] of each sparse stage (conv_input/conv1, conv2, conv3, conv4).
    pub fn stage_shapes(&self) -> [[usize; 3]; 4] {
        let down = |s: [usize; 3]| s.map(|n| (n + 2 - 3) / 2 + 1);
        let s0 = self.grid_size;
        let s1 = down(s0);
        let s2 = down(s1);
        [s0, s1, s2, down(s2)]
    }

    /// Width of the fused feature (the fuser's last output channels).
    pub fn feature_width(&self) -> usize {
        self.fuser_channels[8]
    }

    /// Input channels of conv_out: BEV channels c·D + d of the last stage.
    pub fn bev_in_channels(&self) -> usize {
        self.backbone_channels[4] * self.stage_shapes()[3][0]
    }

    /// Multiply-accumulates of one tracking step (two frames), using the
    /// active-site and rule-pair counts of the reference car scene
    /// (docs/stage1.md §9) for the sparse layers.
    pub fn macs_reference_scene(&self) -> f64 {
        let [c0, c1, c2, c3, c4] = self.backbone_channels.map(|c| c as f64);
        // (rule pairs, c_in, c_out) per layer, per frame.
        let sparse = [
            (5_996.0, 4.0, c0),
            (4.0 * 5_996.0, c1, c1),
            (4_342.0, c1, c2),
            (4.0 * 13_584.0, c2, c2),
            (3_612.0, c2, c3),
            (4.0 * 5_746.0, c3, c3),
            (2_452.0, c3, c4),
            (4.0 * 5_930.0, c4, c4),
        ];
        let [_, _, w] = self.stage_shapes()[3];
        let bev_area = (w * w) as f64;
        let per_frame: f64 = sparse.iter().map(|(r, a, b)| r * a * b).sum::<f64>()
            + bev_area * (self.bev_in_channels() * self.bev_channels) as f64;
        let mut fuser = 0.0;
        let (mut cin, mut side) = (2 * self.bev_channels, w);
        for (&cout, &stride) in self.fuser_channels.iter().zip(&FUSER_STRIDES) {
            side = (side - 1) / stride + 1;
            fuser += (side * side * cin * cout * 9) as f64;
            cin = cout;
        }
        2.0 * per_frame + fuser
    }
}

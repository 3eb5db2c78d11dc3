//! The official state_dict names and shapes of Stage 1 (docs/stage1.md §8.1).

use super::config::Stage1Config;
use crate::model::weights::{TensorSelection, TensorSpec};

/// Prefix of the sparse backbone and conv_out.
pub const BACKBONE: &str = "backbone.backbone.";
/// Prefix of the BEV fuser convs.
pub const FUSER: &str = "fuse.conv.";
/// Prefix of the head.
pub const HEAD: &str = "head.";
/// Prefixes stored in official checkpoints that Stage 1 inference ignores.
pub const IGNORED_PREFIXES: [&str; 2] = ["imm.", "head.criterion."];
/// Batch-norm step counters (int64 scalars), unused at inference.
pub const BN_COUNTER: &str = "num_batches_tracked";

/// Collects the official float tensors and the names of the BN counters.
#[derive(Default)]
struct Table {
    tensors: Vec<TensorSpec>,
    counters: Vec<String>,
}

impl Table {
    fn f32(&mut self, name: String, shape: &[usize]) {
        self.tensors.push(TensorSpec::new(name, shape));
    }

    /// ⟨BN p, C⟩: weight, bias, running_mean, running_var (+ the counter).
    fn bn(&mut self, p: &str, c: usize) {
        for field in ["weight", "bias", "running_mean", "running_var"] {
            self.f32(format!("{p}.{field}"), &[c]);
        }
        self.counters.push(format!("{p}.{BN_COUNTER}"));
    }

    fn spconv(&mut self, name: String, cin: usize, cout: usize) {
        self.f32(name, &[cout, 3, 3, 3, cin]);
    }

    /// Two SparseBasicBlocks of width c under `stage` (indices from `first`).
    fn blocks(&mut self, stage: &str, first: usize, c: usize) {
        for b in first..first + 2 {
            for j in 1..=2 {
                self.spconv(format!("{BACKBONE}{stage}.{b}.conv{j}.weight"), c, c);
                self.f32(format!("{BACKBONE}{stage}.{b}.conv{j}.bias"), &[c]);
                self.bn(&format!("{BACKBONE}{stage}.{b}.bn{j}"), c);
            }
        }
    }
}

fn table(cfg: &Stage1Config) -> Table {
    let mut t = Table::default();
    let [c0, c1, c2, c3, c4] = cfg.backbone_channels;
    t.spconv(format!("{BACKBONE}conv_input.0.weight"), 4, c0);
    t.bn(&format!("{BACKBONE}conv_input.1"), c0);
    t.blocks("conv1", 0, c1);
    for (stage, cin, c) in [("conv2", c1, c2), ("conv3", c2, c3), ("conv4", c3, c4)] {
        t.spconv(format!("{BACKBONE}{stage}.0.0.weight"), cin, c);
        t.bn(&format!("{BACKBONE}{stage}.0.1"), c);
        t.blocks(stage, 1, c);
    }
    let conv_out = [cfg.bev_channels, cfg.bev_in_channels(), 1, 1];
    t.f32(format!("{BACKBONE}conv_out.conv.weight"), &conv_out);
    t.bn(&format!("{BACKBONE}conv_out.bn"), cfg.bev_channels);
    let mut cin = 2 * cfg.bev_channels;
    for (i, &cout) in cfg.fuser_channels.iter().enumerate() {
        t.f32(format!("{FUSER}{i}.conv.weight"), &[cout, cin, 3, 3]);
        t.bn(&format!("{FUSER}{i}.bn"), cout);
        cin = cout;
    }
    let [h0, h1, h2] = cfg.head_widths;
    let feat = cfg.feature_width();
    for (idx, (inp, out)) in [(0, (feat, h0)), (3, (h0, h1)), (6, (h1, h2))] {
        t.f32(format!("{HEAD}regression_head.{idx}.weight"), &[out, inp]);
        t.bn(&format!("{HEAD}regression_head.{}", idx + 1), out);
    }
    t.f32(format!("{HEAD}regression_head.9.weight"), &[6, h2]);
    t.f32(format!("{HEAD}regression_head.9.bias"), &[6]);
    if cfg.box_aware {
        t.f32(format!("{HEAD}wlh_mlp.0.weight"), &[cfg.wlh_hidden, 3]);
        t.f32(format!("{HEAD}wlh_mlp.0.bias"), &[cfg.wlh_hidden]);
        t.bn(&format!("{HEAD}wlh_mlp.1"), cfg.wlh_hidden);
        t.f32(format!("{HEAD}wlh_mlp.3.weight"), &[feat, cfg.wlh_hidden]);
        t.f32(format!("{HEAD}wlh_mlp.3.bias"), &[feat]);
    }
    t
}

/// Every float tensor a weights file must hold for `cfg`, in official order.
pub fn stage1_tensors(cfg: &Stage1Config) -> Vec<TensorSpec> {
    table(cfg).tensors
}

/// The names of the BN step counters that official checkpoints also hold.
pub fn stage1_bn_counters(cfg: &Stage1Config) -> Vec<String> {
    table(cfg).counters
}

/// The part of a weights file Stage 1 checks: everything but the IMM, the
/// training loss's flow model and the BN counters.
pub fn stage1_selection() -> TensorSelection {
    TensorSelection {
        scope: String::new(),
        ignored_prefixes: IGNORED_PREFIXES.iter().map(|p| p.to_string()).collect(),
        ignored_suffixes: vec![BN_COUNTER.to_string()],
    }
}

/// Number of learnable parameters (BN running statistics excluded).
pub fn learnable_parameters(specs: &[TensorSpec]) -> usize {
    specs
        .iter()
        .filter(|s| !(s.name.ends_with("running_mean") || s.name.ends_with("running_var")))
        .map(TensorSpec::numel)
        .sum()
}

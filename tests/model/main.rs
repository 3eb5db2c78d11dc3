//! Model tests, one test binary: Stage 1 (dense tail, golden fixtures),
//! the IMM (config, weights, CPU reference, WGSL passes), both recorded in
//! one frame program, the checkpoint converter and the trainer's export and
//! inference input. Each module was its own test crate (tests/README.md).

#[path = "../cli_common/mod.rs"]
mod cli_common;
#[path = "../common/mod.rs"]
mod common;
#[path = "../imm_common/mod.rs"]
mod imm_common;
#[path = "../stage1_common/mod.rs"]
mod stage1_common;

mod checkpoint_conversion;
mod frame_program;
mod imm_config;
mod imm_gpu;
mod imm_reference;
mod imm_weights;
mod stage1_dense;
mod stage1_golden;
mod stage1_search;
mod stage1_sweep;
mod train_export;
mod train_inference_input;

//! Fuzzes the nuScenes table loader: the input is split at 0xFF bytes into
//! the nine tables (missing ones are `[]`), then indexed and cross-checked.
#![no_main]

use std::path::{Path, PathBuf};

use libfuzzer_sys::fuzz_target;
use trajtrack::data::nuscenes::{NuScenesIndex, TABLES};

fuzz_target!(|data: &[u8]| {
    let mut parts: Vec<&[u8]> = data.split(|&b| b == 0xFF).collect();
    parts.resize(TABLES.len(), b"[]");
    let paths: Vec<PathBuf> = TABLES.iter().map(|t| Path::new("fuzz").join(format!("{t}.json"))).collect();
    let tables = std::array::from_fn(|i| (paths[i].as_path(), parts[i]));
    let _ = NuScenesIndex::from_tables(tables);
});

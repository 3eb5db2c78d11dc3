// Writes indirect-dispatch arguments from a count that lives on the GPU:
// args = (ceil(count / per_group), 1, 1), with the x count capped at
// max_groups (at most the device's dispatch limit, checked on the host). The
// ceiling is taken without count + per_group - 1, which wraps for counts near
// 2^32, so the cap holds for every count: wgpu's check of indirect arguments
// may be skipped (src/gpu/device.rs, instance_descriptor).

struct Params {
    per_group: u32,
    max_groups: u32,
}

@group(0) @binding(0) var<storage, read> p: Params;
@group(0) @binding(1) var<storage, read> count: array<u32>;
@group(0) @binding(2) var<storage, read_write> args: array<u32>;

@compute @workgroup_size(1)
fn main() {
    let n = count[0];
    let groups = n / p.per_group + select(0u, 1u, n % p.per_group != 0u);
    args[0] = min(groups, p.max_groups);
    args[1] = 1u;
    args[2] = 1u;
}

// Writes indirect-dispatch arguments from a count that lives on the GPU:
// args = (ceil(count / per_group), 1, 1), with the x count capped at max_groups.

struct Params {
    per_group: u32,
    max_groups: u32,
}

@group(0) @binding(0) var<storage, read> p: Params;
@group(0) @binding(1) var<storage, read> count: array<u32>;
@group(0) @binding(2) var<storage, read_write> args: array<u32>;

@compute @workgroup_size(1)
fn main() {
    args[0] = min((count[0] + p.per_group - 1u) / p.per_group, p.max_groups);
    args[1] = 1u;
    args[2] = 1u;
}

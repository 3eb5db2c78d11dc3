//! The kernel contract (docs/gpu-runtime.md §5.1): every WGSL file parsed
//! with naga, every entry point checked against the host's [`Kernel`]:
//! the parameter struct at binding 0 (name, size, every field's offset),
//! then exactly the tensors the host binds at 1..=N, by name. A file's entry
//! points and the host's kernels must be the same set. No GPU needed.

use naga::valid::{Capabilities, ValidationFlags, Validator};
use naga::{AddressSpace, Expression, Literal, Module, TypeInner};
use std::collections::BTreeMap;
use trajtrack::gpu::{Shader, WgslConst};
use trajtrack::ops::{Contract, PRELUDE, WgslStruct};
use trajtrack::ops::{
    attention, conv2d, elementwise, glue, indirect, layer_norm, linear, pool, softmax, sparse,
    sparse_conv, voxelize,
};

/// The named struct `name` of `module`: its span and its members'
/// (name, offset).
fn wgsl_struct(module: &Module, name: &str) -> (usize, Vec<(String, usize)>) {
    let found = module
        .types
        .iter()
        .find(|(_, t)| t.name.as_deref() == Some(name));
    let Some((_, ty)) = found else {
        panic!("no struct {name} in the WGSL");
    };
    let TypeInner::Struct { members, span } = &ty.inner else {
        panic!("{name} is not a struct");
    };
    let fields = members
        .iter()
        .map(|m| (m.name.clone().unwrap_or_default(), m.offset as usize))
        .collect();
    (*span as usize, fields)
}

/// Fails unless the WGSL struct `T::WGSL` has `T`'s size and fields.
fn check_struct<T: WgslStruct>(module: &Module) {
    check_layout(module, T::WGSL, std::mem::size_of::<T>(), T::FIELDS);
}

fn check_layout(module: &Module, name: &str, size: usize, fields: &[(&str, usize)]) {
    let (span, members) = wgsl_struct(module, name);
    let want: Vec<(String, usize)> = fields.iter().map(|&(n, o)| (n.to_string(), o)).collect();
    assert_eq!(
        members, want,
        "fields (name, offset) of {name}: WGSL vs host"
    );
    assert_eq!(span, size, "size of {name}: WGSL vs host");
}

/// Parses and validates `file`'s source, then checks each contract, and
/// that the file has no entry point without one.
fn check_shader(contracts: &[Contract]) -> Module {
    let shader = contracts[0].shader;
    assert!(contracts.iter().all(|c| c.shader.file == shader.file));
    assert_eq!(
        shader.prelude, PRELUDE,
        "{}: the shared prelude",
        shader.file
    );
    let source = shader.wgsl();
    let module = naga::front::wgsl::parse_str(&source)
        .unwrap_or_else(|e| panic!("{}: {}", shader.file, e.emit_to_string(&source)));
    let info = Validator::new(ValidationFlags::all(), Capabilities::all())
        .validate(&module)
        .unwrap_or_else(|e| panic!("{}: {}", shader.file, e.emit_to_string(&source)));
    let mut entries: Vec<&str> = module
        .entry_points
        .iter()
        .map(|e| e.name.as_str())
        .collect();
    let mut hosted: Vec<&str> = contracts.iter().map(|c| c.entry).collect();
    entries.sort_unstable();
    hosted.sort_unstable();
    assert_eq!(
        entries, hosted,
        "{}: entry points vs host kernels",
        shader.file
    );
    for c in contracts {
        let at = format!("{}:{}", shader.file, c.entry);
        let index = module
            .entry_points
            .iter()
            .position(|e| e.name == c.entry)
            .unwrap();
        let uses = info.get_entry_point(index);
        // The bindings the entry point uses, which is what an automatic
        // layout holds and the host must bind.
        let mut bound = BTreeMap::new();
        for (h, g) in module.global_variables.iter() {
            if let (false, Some(rb)) = (uses[h].is_empty(), &g.binding) {
                assert_eq!(rb.group, 0, "{at}: everything is in group 0");
                let AddressSpace::Storage { .. } = g.space else {
                    panic!("{at}: binding {} is not a storage buffer", rb.binding);
                };
                let old = bound.insert(rb.binding, g);
                assert!(old.is_none(), "{at}: binding {} used twice", rb.binding);
            }
        }
        let want: Vec<u32> = (0..=c.tensors.len() as u32).collect();
        assert_eq!(
            bound.keys().copied().collect::<Vec<_>>(),
            want,
            "{at}: bindings used vs parameters + {} host tensors",
            c.tensors.len()
        );
        let params = module.types[bound[&0].ty].name.as_deref();
        assert_eq!(
            params,
            Some(c.params),
            "{at}: parameter struct at binding 0"
        );
        check_layout(&module, c.params, c.params_size, c.fields);
        let names: Vec<&str> = (1..=c.tensors.len() as u32)
            .map(|b| bound[&b].name.as_deref().unwrap_or(""))
            .collect();
        assert_eq!(names, c.tensors, "{at}: tensors at bindings 1..");
        for b in 1..=c.tensors.len() as u32 {
            let ty = &module.types[bound[&b].ty].inner;
            assert!(
                matches!(ty, TypeInner::Array { .. }),
                "{at}: binding {b} is a tensor (a runtime-sized array)"
            );
        }
    }
    module
}

/// The prelude as naga reads it: every constant with its Rust value, bit
/// for bit.
#[test]
fn prelude_constants_read_back_exactly() {
    let prelude = Shader {
        file: "prelude",
        source: "",
        prelude: PRELUDE,
    };
    let source = prelude.wgsl();
    let module = naga::front::wgsl::parse_str(&source).unwrap();
    assert_eq!(module.constants.len(), PRELUDE.len());
    for c in PRELUDE {
        let (_, k) = module
            .constants
            .iter()
            .find(|(_, k)| k.name.as_deref() == Some(c.name()))
            .unwrap_or_else(|| panic!("{} missing", c.name()));
        let read = match (module.global_expressions[k.init].clone(), c) {
            (Expression::Literal(Literal::U32(v)), WgslConst::U32(..)) => {
                WgslConst::U32(c.name(), v)
            }
            (Expression::Literal(Literal::F32(v)), WgslConst::F32(..)) => {
                WgslConst::F32(c.name(), v)
            }
            (e, _) => panic!("{}: read as {e:?}", c.name()),
        };
        match (read, *c) {
            (WgslConst::F32(_, a), WgslConst::F32(_, b)) => assert_eq!(a.to_bits(), b.to_bits()),
            (a, b) => assert_eq!(a, b),
        }
    }
}

#[test]
fn attention_wgsl() {
    check_shader(&[attention::ATTENTION.contract()]);
}

#[test]
fn conv2d_wgsl() {
    check_shader(&[conv2d::CONV3X3.contract(), conv2d::CONV1X1.contract()]);
}

#[test]
fn indirect_wgsl() {
    check_shader(&[indirect::DISPATCH_ARGS.contract()]);
}

#[test]
fn elementwise_wgsl() {
    check_shader(&[elementwise::ADD.contract()]);
}

#[test]
fn glue_wgsl() {
    check_shader(&[
        glue::MEAN_ROWS.contract(),
        glue::LATENT.contract(),
        glue::APPEND_TOKEN.contract(),
        glue::ADD_ROWS.contract(),
        glue::ADD_LAYER_NORM.contract(),
    ]);
}

#[test]
fn layer_norm_wgsl() {
    check_shader(&[layer_norm::LAYER_NORM.contract()]);
}

#[test]
fn linear_wgsl() {
    check_shader(&[linear::LINEAR.contract()]);
}

#[test]
fn pool_wgsl() {
    check_shader(&[pool::GLOBAL_MAX.contract()]);
}

#[test]
fn softmax_wgsl() {
    check_shader(&[softmax::SOFTMAX.contract()]);
}

#[test]
fn sparse_conv_wgsl() {
    check_shader(&[
        sparse_conv::SPARSE_CONV.contract(),
        sparse_conv::BEV_ZERO.contract(),
        sparse_conv::BEV_SCATTER.contract(),
    ]);
}

#[test]
fn sparse_set_wgsl() {
    check_shader(&[
        sparse::CLEAR.contract(),
        sparse::SCAN_CHUNKS.contract(),
        sparse::SCAN_TOTALS.contract(),
        sparse::EMIT.contract(),
        sparse::TABLE.contract(),
        sparse::PROPOSE.contract(),
    ]);
}

#[test]
fn voxelize_wgsl() {
    let module = check_shader(&[
        voxelize::CROP_RESET.contract(),
        voxelize::CROP.contract(),
        voxelize::CROP_EMPTY.contract(),
        voxelize::MARK.contract(),
        voxelize::RESET.contract(),
        voxelize::GATHER.contract(),
        voxelize::ACCUMULATE.contract(),
        voxelize::MEAN.contract(),
    ]);
    // The items tensor is an array of CropItem: the host's items, field by field.
    check_struct::<voxelize::CropItem>(&module);
    let items = module
        .global_variables
        .iter()
        .find(|(_, g)| g.name.as_deref() == Some("cr_items"))
        .map(|(_, g)| &module.types[g.ty].inner);
    let Some(TypeInner::Array { stride, .. }) = items else {
        panic!("cr_items is not an array");
    };
    assert_eq!(*stride as usize, std::mem::size_of::<voxelize::CropItem>());
}

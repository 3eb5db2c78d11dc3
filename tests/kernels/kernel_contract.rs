//! The kernel contract (docs/gpu-runtime.md §5.1): every WGSL file parsed
//! with naga, every entry point checked against the host's [`Kernel`]:
//! the parameter struct at binding 0 (name, size, every field's offset),
//! then exactly the tensors the host binds at 1..=N, by name, and its
//! optional inputs: each flagged by a `u32` parameter that every function
//! reading the input reads too, and bound by the rule
//! [`Contract::check_bindings`] enforces at every step (the placeholder
//! when absent, a tensor bound in no other slot when present). A file's
//! entry points and the host's kernels must be the same set. No GPU needed.

use naga::valid::{Capabilities, ValidationFlags, Validator};
use naga::{AddressSpace, Expression, Function, Handle, Literal, Module, ScalarKind, TypeInner};
use std::collections::BTreeMap;
use trajtrack::gpu::{Shader, WgslConst};
use trajtrack::ops::{BindingFault, Contract, PRELUDE, WgslStruct};
use trajtrack::ops::{
    attention, conv2d, elementwise, glue, indirect, layer_norm, linear, pool, rowwise, softmax,
    sparse, sparse_conv, sweep, voxelize,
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
        let global = |name: &str| {
            let found = module
                .global_variables
                .iter()
                .find(|(_, g)| g.name.as_deref() == Some(name) && g.binding.is_some());
            found.map(|(h, _)| h).unwrap()
        };
        check_flags_read(&module, c, &at, global);
        check_binding_rule(c, &at);
    }
    module
}

/// Fails unless every optional input of `c` has a `u32` flag in the
/// parameter struct, and every function of the module that reads the
/// input reads the flag too.
fn check_flags_read(
    module: &Module,
    c: &Contract,
    at: &str,
    global: impl Fn(&str) -> Handle<naga::GlobalVariable>,
) {
    let params = global(
        module
            .global_variables
            .iter()
            .find(|(_, g)| {
                g.binding.as_ref().is_some_and(|b| b.binding == 0)
                    && module.types[g.ty].name.as_deref() == Some(c.params)
            })
            .and_then(|(_, g)| g.name.as_deref())
            .unwrap(),
    );
    let TypeInner::Struct { members, .. } = &module.types[module.global_variables[params].ty].inner
    else {
        panic!("{at}: the parameters are not a struct");
    };
    let functions: Vec<&Function> = module
        .functions
        .iter()
        .map(|(_, f)| f)
        .chain(module.entry_points.iter().map(|e| &e.function))
        .collect();
    for opt in c.optional {
        assert!(
            c.tensors.contains(&opt.tensor),
            "{at}: optional input {} is not one of its tensors",
            opt.tensor
        );
        let index = members
            .iter()
            .position(|m| m.name.as_deref() == Some(opt.flag))
            .unwrap_or_else(|| panic!("{at}: no parameter {} flags {}", opt.flag, opt.tensor));
        let TypeInner::Scalar(s) = module.types[members[index].ty].inner else {
            panic!("{at}: flag {} is not a scalar", opt.flag);
        };
        assert!(
            s.kind == ScalarKind::Uint && s.width == 4,
            "{at}: flag {} is not a u32",
            opt.flag
        );
        let input = global(opt.tensor);
        let mut readers = 0;
        for f in functions.iter().filter(|f| {
            f.expressions
                .iter()
                .any(|(_, e)| matches!(e, Expression::GlobalVariable(h) if *h == input))
        }) {
            readers += 1;
            let reads_flag = f.expressions.iter().any(|(_, e)| match *e {
                Expression::AccessIndex { base, index: i } => {
                    i as usize == index
                        && matches!(f.expressions[base], Expression::GlobalVariable(h) if h == params)
                }
                _ => false,
            });
            assert!(
                reads_flag,
                "{at}: a function reading optional {} does not read its flag {}",
                opt.tensor, opt.flag
            );
        }
        assert!(readers > 0, "{at}: optional {} is never read", opt.tensor);
    }
}

/// Binds `c`'s slots to distinct stand-in tensors (0 is the placeholder)
/// and checks [`Contract::check_bindings`]: all present passes; a required
/// slot on the placeholder fails; an optional slot flagged present fails on
/// the placeholder or on a tensor bound in another slot, and flagged absent
/// passes only on the placeholder.
fn check_binding_rule(c: &Contract, at: &str) {
    let n = c.tensors.len();
    let is_absent = |t: usize| t == 0;
    let flag_at = |flag: &str| c.fields.iter().find(|&&(f, _)| f == flag).unwrap().1;
    let with_flags = |on: bool| {
        let mut p = vec![0u8; c.params_size];
        for opt in c.optional {
            let at = flag_at(opt.flag);
            p[at..at + 4].copy_from_slice(&u32::from(on).to_ne_bytes());
        }
        p
    };
    let distinct: Vec<usize> = (1..=n).collect();
    let present = with_flags(true);
    let check = |p: &[u8], t: &[usize]| c.check_bindings(p, t, is_absent);
    assert_eq!(check(&present, &distinct), Ok(()), "{at}: all present");
    let optional = |i: usize| c.optional.iter().find(|o| o.tensor == c.tensors[i]);
    for i in 0..n {
        let mut t = distinct.clone();
        let name = c.tensors[i];
        let Some(opt) = optional(i) else {
            t[i] = 0;
            let want = Err(BindingFault::RequiredAbsent { slot: i, name });
            assert_eq!(check(&present, &t), want, "{at}: {name} on the placeholder");
            continue;
        };
        t[i] = 0;
        let want = Err(BindingFault::PresentAbsent { slot: i, name });
        assert_eq!(
            check(&present, &t),
            want,
            "{at}: {name} present on the placeholder"
        );
        for j in (0..n).filter(|&j| j != i) {
            let mut t = distinct.clone();
            t[i] = t[j];
            let first = i.min(j);
            let (slot, other) = (first, i + j - first);
            let fault = check(&present, &t);
            let aliased = |slot: usize, other: usize| {
                Err(BindingFault::Aliased {
                    slot,
                    name: c.tensors[slot],
                    other: c.tensors[other],
                })
            };
            assert!(
                fault == aliased(slot, other) || fault == aliased(i, j),
                "{at}: {name} present on {}'s tensor: {fault:?}",
                c.tensors[j]
            );
        }
        // Absent: every slot this flag covers on the placeholder passes;
        // this one on a tensor fails.
        let mut p = present.clone();
        let f = flag_at(opt.flag);
        p[f..f + 4].fill(0);
        let mut t = distinct.clone();
        for k in (0..n).filter(|&k| optional(k).is_some_and(|o| o.flag == opt.flag)) {
            t[k] = 0;
        }
        assert_eq!(check(&p, &t), Ok(()), "{at}: {name} absent");
        t[i] = distinct[i];
        let want = Err(BindingFault::AbsentBound { slot: i, name });
        assert_eq!(check(&p, &t), want, "{at}: {name} absent but bound");
    }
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

/// The kernels known to take an optional input declare it: the sparse
/// conv's residual and the fed-back token's previous tokens and output.
#[test]
fn optional_inputs_declared() {
    let declared = |c: Contract| {
        let mut v: Vec<(&str, &str)> = c.optional.iter().map(|o| (o.tensor, o.flag)).collect();
        v.sort_unstable();
        v
    };
    for conv in [sparse_conv::SPARSE_CONV, sparse_conv::SPARSE_CONV_TILED] {
        assert_eq!(declared(conv.contract()), [("res", "residual")]);
    }
    assert_eq!(
        declared(glue::APPEND_TOKEN.contract()),
        [("app_prev", "has_prev"), ("app_y", "has_prev")]
    );
}

#[test]
fn attention_wgsl() {
    check_shader(&[attention::ATTENTION.contract()]);
}

#[test]
fn conv2d_wgsl() {
    check_shader(&[
        conv2d::CONV3X3.contract(),
        conv2d::CONV1X1.contract(),
        conv2d::CONV_TILED.contract(),
    ]);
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
fn rowwise_wgsl() {
    let module = check_shader(&[rowwise::IMM.contract(), rowwise::HEAD.contract()]);
    // The records tensor is an array of Lin: the host's records, field by field.
    check_struct_array::<rowwise::Lin>(&module, "lin");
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
        sparse_conv::SPARSE_CONV_TILED.contract(),
        sparse_conv::BEV_GATHER.contract(),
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
        sweep::SWEEP_COUNT.contract(),
        sweep::SWEEP_SCAN.contract(),
        sweep::SWEEP_SCATTER.contract(),
    ]);
    // The items tensor is an array of CropItem: the host's items, field by field.
    check_struct_array::<voxelize::CropItem>(&module, "cr_items");
}

/// Checks `T` against its WGSL struct and that the global `name` is an
/// array of it with the host's element size as its stride.
fn check_struct_array<T: WgslStruct>(module: &Module, name: &str) {
    check_struct::<T>(module);
    let array = module
        .global_variables
        .iter()
        .find(|(_, g)| g.name.as_deref() == Some(name))
        .map(|(_, g)| &module.types[g.ty].inner);
    let Some(TypeInner::Array { stride, .. }) = array else {
        panic!("{name} is not an array");
    };
    assert_eq!(*stride as usize, std::mem::size_of::<T>());
}

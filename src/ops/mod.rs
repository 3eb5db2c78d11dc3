//! One host wrapper per kernel family, each with its plain CPU reference.
//!
//! A wrapper checks tensor sizes, fetches its (cached) pipeline and appends
//! one step to a [`ProgramBuilder`]. The `*_ref`
//! functions compute the same result on the CPU in f64.

use crate::gpu::{Dispatch, GpuError, ProgramBuilder, Shader, TensorId, WgslConst};
use std::marker::PhantomData;

/// The prelude of every kernel's shader: the constants the host and the
/// WGSL share, declared from their Rust definitions so they are written once.
pub const PRELUDE: &[WgslConst] = &[
    WgslConst::U32("NONE", sparse::NONE),
    WgslConst::U32("CHUNK", sparse::CHUNK as u32),
    WgslConst::U32("CONV_TILE", sparse::CONV_TILE as u32),
    WgslConst::U32("TILED_SITES", sparse::TILED_SITES as u32),
    WgslConst::U32("TILED_LANES", sparse::TILED_LANES as u32),
    WgslConst::U32("TILED_QUADS", sparse::TILED_QUADS as u32),
    WgslConst::U32("CONV_TILED_LANES", conv2d::TILED_LANES as u32),
    WgslConst::U32("SITE_GROUP", sparse::SITE_GROUP as u32),
    WgslConst::U32("MAX_HEAD_DIM", attention::MAX_HEAD_DIM as u32),
    WgslConst::U32("MAX_HEAD_PAIRS", attention::MAX_HEAD_DIM.div_ceil(2) as u32),
    WgslConst::U32("ACC_WORDS", voxelize::ACC_WORDS as u32),
    WgslConst::U32("SWEEP_BLOCK", sweep::BLOCK as u32),
    WgslConst::F32("LN_EPS", glue::LN_EPS),
    WgslConst::U32("ROW_LANES", rowwise::LANES as u32),
    WgslConst::U32("IMM_RECORDS", rowwise::RECORDS_PER_LAYER as u32),
];

/// Workgroups needed to cover `n` items, `per` per workgroup.
pub(crate) fn groups(n: usize, per: usize) -> u32 {
    n.div_ceil(per).max(1) as u32
}

/// Fails unless tensor `t` holds at least `need` elements.
pub(crate) fn check_len(
    b: &ProgramBuilder,
    t: TensorId,
    need: usize,
    role: &str,
) -> Result<(), GpuError> {
    if b.len(t) < need {
        return Err(GpuError::Shape {
            tensor: b.label(t).to_string(),
            message: format!("as {role} it needs {need} elements, has {}", b.len(t)),
        });
    }
    Ok(())
}

/// A `#[repr(C)]` struct the host writes and a WGSL struct of the same name
/// reads: a kernel's parameters, or an element of a tensor of structs. Made
/// by `wgsl_struct!`, whose fields are 4-byte scalars or arrays of them, so
/// the struct has no padding on either side.
pub trait WgslStruct: bytemuck::Pod {
    /// Name of the WGSL struct.
    const WGSL: &'static str;
    /// Every field's name and byte offset, in declaration order.
    const FIELDS: &'static [(&'static str, usize)];
}

/// Declares a [`WgslStruct`]: `struct Name as "WgslName" { fields }`.
macro_rules! wgsl_struct {
    (
        $(#[$m:meta])*
        $vis:vis struct $name:ident as $wgsl:literal {
            $($(#[$fm:meta])* $fvis:vis $f:ident: $t:ty),* $(,)?
        }
    ) => {
        $(#[$m])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
        $vis struct $name {
            $($(#[$fm])* $fvis $f: $t),*
        }

        impl $crate::ops::WgslStruct for $name {
            const WGSL: &'static str = $wgsl;
            const FIELDS: &'static [(&'static str, usize)] =
                &[$((stringify!($f), std::mem::offset_of!($name, $f))),*];
        }
    };
}

pub mod attention;
pub mod conv2d;
pub mod elementwise;
pub mod glue;
pub mod indirect;
pub mod layer_norm;
pub mod linear;
pub mod pool;
pub mod rowwise;
pub mod softmax;
pub mod sparse;
pub mod sparse_conv;
pub mod sweep;
pub mod variant;
pub mod voxelize;

/// One kernel entry point as the host calls it: its shader, its parameter
/// struct `P` (bound at binding 0), the `N` storage buffers it binds at
/// bindings 1..=N, named as the WGSL declares them, and which of those are
/// optional inputs. `tests/kernels/kernel_contract.rs` checks all of it
/// against the WGSL.
#[derive(Debug)]
pub struct Kernel<P, const N: usize> {
    /// The WGSL file.
    pub shader: Shader,
    /// The entry point.
    pub entry: &'static str,
    /// WGSL names of the tensors at bindings 1..=N.
    pub tensors: [&'static str; N],
    /// The optional inputs among `tensors`.
    pub optional: &'static [Optional],
    params: PhantomData<fn(&P)>,
}

/// An optional input of a kernel: a tensor slot and the `u32` parameter
/// field that says whether a step has it. With the flag 0 the slot holds
/// the program's placeholder ([`ProgramBuilder::absent`]) and the shader
/// does not read it; with the flag set it holds a tensor bound in no other
/// slot of the step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Optional {
    /// WGSL name of the tensor (one of the kernel's tensors).
    pub tensor: &'static str,
    /// Name of the parameter field: nonzero present, 0 absent.
    pub flag: &'static str,
}

/// How a step's tensors break its kernel's optional inputs
/// ([`Contract::check_bindings`]); `slot` indexes the kernel's tensors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BindingFault {
    /// A required tensor slot holds the placeholder.
    #[error("required input `{name}` is bound to the absent placeholder")]
    RequiredAbsent {
        /// Index of the slot.
        slot: usize,
        /// Its WGSL name.
        name: &'static str,
    },
    /// An optional slot flagged present holds the placeholder.
    #[error("optional input `{name}` is flagged present but bound to the absent placeholder")]
    PresentAbsent {
        /// Index of the slot.
        slot: usize,
        /// Its WGSL name.
        name: &'static str,
    },
    /// An optional slot flagged absent holds a tensor, not the placeholder.
    #[error("optional input `{name}` is flagged absent but bound to a tensor")]
    AbsentBound {
        /// Index of the slot.
        slot: usize,
        /// Its WGSL name.
        name: &'static str,
    },
    /// An optional slot flagged present holds a tensor also bound in
    /// another slot of the step.
    #[error("optional input `{name}` is bound to the tensor also bound as `{other}`")]
    Aliased {
        /// Index of the slot.
        slot: usize,
        /// Its WGSL name.
        name: &'static str,
        /// WGSL name of the other slot.
        other: &'static str,
    },
    /// The parameter struct has no `u32` field of the flag's name.
    #[error("optional input `{name}`: no parameter field `{flag}`")]
    NoFlag {
        /// Index of the slot.
        slot: usize,
        /// Its WGSL name.
        name: &'static str,
        /// The flag's name.
        flag: &'static str,
    },
}

impl BindingFault {
    /// Index of the offending slot among the kernel's tensors.
    pub fn slot(&self) -> usize {
        match *self {
            Self::RequiredAbsent { slot, .. }
            | Self::PresentAbsent { slot, .. }
            | Self::AbsentBound { slot, .. }
            | Self::Aliased { slot, .. }
            | Self::NoFlag { slot, .. } => slot,
        }
    }
}

/// A kernel entry's contract with its WGSL, without the generic types.
#[derive(Clone, Debug)]
pub struct Contract {
    /// The WGSL file.
    pub shader: Shader,
    /// The entry point.
    pub entry: &'static str,
    /// WGSL name of the parameter struct at binding 0.
    pub params: &'static str,
    /// Size in bytes of the host's parameter struct.
    pub params_size: usize,
    /// The host struct's fields: name and byte offset.
    pub fields: &'static [(&'static str, usize)],
    /// WGSL names of the tensors at bindings 1..
    pub tensors: Vec<&'static str>,
    /// The optional inputs among `tensors`.
    pub optional: &'static [Optional],
}

impl Contract {
    /// Checks one step's `tensors` (bindings 1.., any handle type) with
    /// parameter bytes `params` against the optional inputs: a required
    /// slot never holds the placeholder (`is_absent`); an optional slot
    /// whose flag is 0 holds it; one whose flag is set holds a tensor that
    /// is neither the placeholder nor bound in another slot.
    pub fn check_bindings<T: Copy + PartialEq>(
        &self,
        params: &[u8],
        tensors: &[T],
        is_absent: impl Fn(T) -> bool,
    ) -> Result<(), BindingFault> {
        for (slot, (&name, &t)) in self.tensors.iter().zip(tensors).enumerate() {
            let Some(opt) = self.optional.iter().find(|o| o.tensor == name) else {
                if is_absent(t) {
                    return Err(BindingFault::RequiredAbsent { slot, name });
                }
                continue;
            };
            let flag = self
                .fields
                .iter()
                .find(|&&(f, _)| f == opt.flag)
                .and_then(|&(_, at)| params.get(at..at + 4))
                .map(|b| u32::from_ne_bytes([b[0], b[1], b[2], b[3]]))
                .ok_or(BindingFault::NoFlag {
                    slot,
                    name,
                    flag: opt.flag,
                })?;
            match (flag != 0, is_absent(t)) {
                (true, true) => return Err(BindingFault::PresentAbsent { slot, name }),
                (false, false) => return Err(BindingFault::AbsentBound { slot, name }),
                (false, true) => {}
                (true, false) => {
                    let other = (0..tensors.len()).find(|&j| j != slot && tensors[j] == t);
                    if let Some(j) = other {
                        let other = self.tensors[j];
                        return Err(BindingFault::Aliased { slot, name, other });
                    }
                }
            }
        }
        Ok(())
    }
}

impl<P: WgslStruct, const N: usize> Kernel<P, N> {
    /// The entry `entry` of `shader`, binding `tensors` at 1..=N, all required.
    pub const fn new(shader: Shader, entry: &'static str, tensors: [&'static str; N]) -> Self {
        Self {
            shader,
            entry,
            tensors,
            optional: &[],
            params: PhantomData,
        }
    }

    /// The same kernel with the optional inputs `optional`.
    pub const fn with_optional(self, optional: &'static [Optional]) -> Self {
        Self { optional, ..self }
    }

    /// Appends one step of this entry (compiled with the override
    /// `constants`, cached): `params` at binding 0, `tensors` at 1..=N. An
    /// optional input the step does not have is bound to
    /// [`ProgramBuilder::absent`] with its flag 0; bindings that break
    /// [`Contract::check_bindings`] are a [`GpuError::Shape`].
    pub(crate) fn step(
        &self,
        b: &mut ProgramBuilder,
        label: &'static str,
        constants: &[(&str, f64)],
        params: &P,
        tensors: [TensorId; N],
        dispatch: Dispatch,
    ) -> Result<(), GpuError> {
        let bytes = bytemuck::bytes_of(params);
        self.contract()
            .check_bindings(bytes, &tensors, |t| b.is_absent(t))
            .map_err(|fault| GpuError::Shape {
                tensor: b.label(tensors[fault.slot()]).to_string(),
                message: format!("{}:{}: {fault}", self.shader.file, self.entry),
            })?;
        let k = b.gpu().kernel(&self.shader, self.entry, constants)?;
        b.step(label, k, bytes, &tensors, dispatch);
        Ok(())
    }

    /// The contract `tests/kernels/kernel_contract.rs` checks.
    pub fn contract(&self) -> Contract {
        Contract {
            shader: self.shader,
            entry: self.entry,
            params: P::WGSL,
            params_size: std::mem::size_of::<P>(),
            fields: P::FIELDS,
            tensors: self.tensors.to_vec(),
            optional: self.optional,
        }
    }
}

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
    WgslConst::U32("SITE_GROUP", sparse::SITE_GROUP as u32),
    WgslConst::U32("MAX_HEAD_DIM", attention::MAX_HEAD_DIM as u32),
    WgslConst::U32("ACC_WORDS", voxelize::ACC_WORDS as u32),
    WgslConst::F32("LN_EPS", glue::LN_EPS),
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
pub mod softmax;
pub mod sparse;
pub mod sparse_conv;
pub mod voxelize;

/// One kernel entry point as the host calls it: its shader, its parameter
/// struct `P` (bound at binding 0) and the `N` storage buffers it binds at
/// bindings 1..=N, named as the WGSL declares them.
/// `tests/kernels/kernel_contract.rs` checks all three against the WGSL.
#[derive(Debug)]
pub struct Kernel<P, const N: usize> {
    /// The WGSL file.
    pub shader: Shader,
    /// The entry point.
    pub entry: &'static str,
    /// WGSL names of the tensors at bindings 1..=N.
    pub tensors: [&'static str; N],
    params: PhantomData<fn(&P)>,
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
}

impl<P: WgslStruct, const N: usize> Kernel<P, N> {
    /// The entry `entry` of `shader`, binding `tensors` at 1..=N.
    pub const fn new(shader: Shader, entry: &'static str, tensors: [&'static str; N]) -> Self {
        Self {
            shader,
            entry,
            tensors,
            params: PhantomData,
        }
    }

    /// Appends one step of this entry (compiled with the override
    /// `constants`, cached): `params` at binding 0, `tensors` at 1..=N.
    pub(crate) fn step(
        &self,
        b: &mut ProgramBuilder,
        label: &'static str,
        constants: &[(&str, f64)],
        params: &P,
        tensors: [TensorId; N],
        dispatch: Dispatch,
    ) -> Result<(), GpuError> {
        let k = b.gpu().kernel(&self.shader, self.entry, constants)?;
        b.step(label, k, bytemuck::bytes_of(params), &tensors, dispatch);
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
        }
    }
}

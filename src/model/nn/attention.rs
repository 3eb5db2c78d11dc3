//! Standard multi-head attention without any mask (docs/imm.md §3.1): Q, K,
//! V and output projections, held in f64 (the IMM's CPU reference) and
//! recorded with Q/K/V fused.

use super::linear::{Linear, LinearTensors, Param};
use super::source::ParamSource;
use crate::gpu::ProgramBuilder;

/// Multi-head attention of width d with `heads` heads.
#[derive(Clone, Debug)]
pub struct Attention<T = f64> {
    /// `query_proj`.
    pub query: Linear<T>,
    /// `key_proj`.
    pub key: Linear<T>,
    /// `value_proj`.
    pub value: Linear<T>,
    /// `out_proj`.
    pub out: Linear<T>,
    /// Heads.
    pub heads: usize,
}

impl<T: Param> Attention<T> {
    /// Loads `{prefix}.{query,key,value,out}_proj`, each d → d.
    pub fn load<E>(
        src: &mut impl ParamSource<T, Error = E>,
        prefix: &str,
        d: usize,
        heads: usize,
    ) -> Result<Self, E> {
        Ok(Self {
            query: Linear::load(src, &format!("{prefix}.query_proj"), (d, d), false)?,
            key: Linear::load(src, &format!("{prefix}.key_proj"), (d, d), false)?,
            value: Linear::load(src, &format!("{prefix}.value_proj"), (d, d), false)?,
            out: Linear::load(src, &format!("{prefix}.out_proj"), (d, d), false)?,
            heads,
        })
    }

    /// Records the projections: Q/K/V fused into `{name}.qkv` for
    /// self-attention, or Q alone (`{name}.q`) and K/V fused (`{name}.kv`)
    /// for cross-attention, then `{name}.out`.
    pub fn record(&self, b: &mut ProgramBuilder, name: &str, cross: bool) -> AttentionTensors {
        let (q_or_qkv, kv) = if cross {
            let kv = Linear::stacked(&[&self.key, &self.value]);
            (
                self.query.record(b, &format!("{name}.q")),
                Some(kv.record(b, &format!("{name}.kv"))),
            )
        } else {
            let qkv = Linear::stacked(&[&self.query, &self.key, &self.value]);
            (qkv.record(b, &format!("{name}.qkv")), None)
        };
        AttentionTensors {
            q_or_qkv,
            kv,
            out: self.out.record(b, &format!("{name}.out")),
            heads: self.heads,
        }
    }
}

impl Attention<f64> {
    /// The CPU reference in f64: every row of `query_in` attends over all
    /// rows of `memory`.
    pub fn apply(&self, query_in: &[f64], memory: &[f64]) -> Vec<f64> {
        let d = self.query.out;
        let dh = d / self.heads;
        let scale = 1.0 / (dh as f64).sqrt();
        let q = self.query.apply(query_in);
        let k = self.key.apply(memory);
        let v = self.value.apply(memory);
        let mut mixed = vec![0.0; q.len()];
        let mut scores = Vec::new();
        for (qi, out) in q.chunks_exact(d).zip(mixed.chunks_exact_mut(d)) {
            for h in 0..self.heads {
                let cols = h * dh..(h + 1) * dh;
                scores.clear();
                scores.extend(k.chunks_exact(d).map(|kj| {
                    let dot: f64 = qi[cols.clone()]
                        .iter()
                        .zip(&kj[cols.clone()])
                        .map(|(a, b)| a * b)
                        .sum();
                    dot * scale
                }));
                let max = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                scores.iter_mut().for_each(|s| *s = (*s - max).exp());
                let total: f64 = scores.iter().sum();
                for (p, vj) in scores.iter().zip(v.chunks_exact(d)) {
                    for (o, x) in out[cols.clone()].iter_mut().zip(&vj[cols.clone()]) {
                        *o += p / total * x;
                    }
                }
            }
        }
        self.out.apply(&mixed)
    }
}

/// An [`Attention`] recorded into a program: Q/K/V fused for
/// self-attention, Q alone plus K/V fused for cross-attention.
#[derive(Clone, Copy, Debug)]
pub struct AttentionTensors {
    /// The fused Q/K/V projection (self) or Q alone (cross).
    pub q_or_qkv: LinearTensors,
    /// The fused K/V projection (cross-attention only).
    pub kv: Option<LinearTensors>,
    /// The output projection.
    pub out: LinearTensors,
    /// Heads.
    pub heads: usize,
}

//! The inputs and outputs of one IMM call, shared by the GPU path
//! ([`super::gpu`]) and the CPU reference ([`super::reference`]): the
//! targets, their model inputs (docs/imm.md §2), the trajectories and the
//! errors.

use super::config::{ImmConfig, ImmConfigError, ImmFrame};
use super::latent::{Latent, sample_eps};
use super::network::PAST_FEATURES;
use crate::model::weights::WeightsError;

/// Metres per IMM unit: the released code divides positions by 10 (docs/imm.md §2).
pub const METRES_PER_IMM_UNIT: f64 = 10.0;

/// One target to predict: its past box centres and heading.
#[derive(Debug, Clone, PartialEq)]
pub struct ImmTarget {
    /// Past box centres (x, y) in global metres, oldest first,
    /// `history_len` of them.
    pub history: Vec<[f64; 2]>,
    /// Yaw in radians.
    pub heading: f64,
    /// ChaCha8 stream of this target's latent samples (e.g. its track id);
    /// only [`Latent::Sampled`] and [`Latent::PriorMeanAndSampled`] read it.
    pub stream: u64,
}

/// The K predicted trajectories of one target.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectories {
    /// Number of samples K.
    pub samples: usize,
    /// Future steps per sample.
    pub horizon: usize,
    /// Scene origin: the newest history centre as the model sees it
    /// (rounded to f32 IMM units), in metres.
    pub origin: [f64; 2],
    /// Offsets from `origin` in metres, `[samples, horizon]`, sample-major.
    pub offsets: Vec<[f64; 2]>,
}

impl Trajectories {
    /// Global position in metres of sample `k` at future step `step`.
    pub fn position(&self, k: usize, step: usize) -> Option<[f64; 2]> {
        if step >= self.horizon {
            return None;
        }
        let [dx, dy] = *self.offsets.get(k * self.horizon + step)?;
        Some([self.origin[0] + dx, self.origin[1] + dy])
    }
}

/// Errors of IMM loading or inference.
#[derive(Debug, thiserror::Error)]
pub enum ImmError {
    /// The weight file is unreadable or does not match the model.
    #[error(transparent)]
    Weights(#[from] WeightsError),
    /// The stored configuration is unusable.
    #[error("{path}: {source}")]
    Config {
        /// Weight file.
        path: String,
        /// What is wrong.
        source: ImmConfigError,
    },
    /// A target has the wrong number of history boxes.
    #[error("IMM target {target}: {found} history boxes, the model needs {expected}")]
    HistoryLength {
        /// Index of the target in the batch.
        target: usize,
        /// Required count.
        expected: usize,
        /// Given count.
        found: usize,
    },
    /// A target has a NaN or infinite coordinate or heading.
    #[error("IMM target {target}: non-finite history or heading")]
    NonFinite {
        /// Index of the target in the batch.
        target: usize,
    },
    /// The GPU failed, or a batch does not fit the GPU program.
    #[error(transparent)]
    Gpu(#[from] crate::gpu::GpuError),
    /// Injected ε has the wrong size or is non-finite.
    #[error(
        "injected epsilon: {found} values, expected {expected} (targets × samples × nz), all finite"
    )]
    Epsilon {
        /// Required length.
        expected: usize,
        /// Given length.
        found: usize,
    },
}

/// Checks a batch and prepares each target with its ε `[samples, nz]`
/// (zeros for [`Latent::PriorMean`] and the first of
/// [`Latent::PriorMeanAndSampled`]).
pub(crate) fn prepare_batch(
    config: &ImmConfig,
    targets: &[ImmTarget],
    latent: &Latent,
) -> Result<Vec<(PreparedTarget, Vec<f64>)>, ImmError> {
    let k = latent.sample_count(config);
    let nz = config.nz;
    if let Latent::Injected { eps, .. } = latent {
        let expected = targets.len() * k * nz;
        if eps.len() != expected || eps.iter().any(|e| !e.is_finite()) {
            return Err(ImmError::Epsilon {
                expected,
                found: eps.len(),
            });
        }
    }
    targets
        .iter()
        .enumerate()
        .map(|(index, target)| {
            let inputs = PreparedTarget::new(config, index, target)?;
            let eps = match latent {
                Latent::PriorMean => vec![0.0; nz],
                Latent::Sampled => sample_eps(config, target.stream),
                Latent::PriorMeanAndSampled => {
                    let mut eps = vec![0.0; nz];
                    eps.extend(sample_eps(config, target.stream));
                    eps
                }
                Latent::Injected { eps, .. } => eps[index * k * nz..(index + 1) * k * nz].to_vec(),
            };
            Ok((inputs, eps))
        })
        .collect()
}

/// A target's model inputs (docs/imm.md §2): positions in IMM units rounded to f32,
/// differences taken in f32 as the reference does, everything later in f64.
pub(crate) struct PreparedTarget {
    /// Past feature rows `[history_len, 6]`: s_t, v̄_t, h.
    pub(crate) features: Vec<f64>,
    /// The network's heading input: (cos ψ, sin ψ) of the f32-rounded yaw, or
    /// (1, 0) in the heading frame.
    pub(crate) heading_vec: [f64; 2],
    /// Newest history position in IMM units.
    origin: [f64; 2],
    /// From the network's coordinates back to global offsets.
    frame: FrameMap,
}

/// The map from the network's outputs to global offsets (docs/imm.md §2.1).
enum FrameMap {
    /// [`ImmFrame::Released`]: the outputs are the offsets.
    Identity,
    /// [`ImmFrame::HeadingResidual`]: offset_j = Rᵀ(y_j + (j+1)·v).
    HeadingResidual {
        /// (cos ψ, sin ψ) of the f32-rounded yaw: R rotates by −ψ.
        axes: [f64; 2],
        /// The newest velocity in the heading's axes, IMM units.
        velocity: [f64; 2],
    },
}

impl FrameMap {
    /// R·x: global axes to the heading's.
    fn rotate_in([c, s]: [f64; 2], [x, y]: [f64; 2]) -> [f64; 2] {
        [c * x + s * y, -s * x + c * y]
    }

    /// A global difference `x` (IMM units) as the network sees it.
    fn inward(&self, x: [f64; 2]) -> [f64; 2] {
        match *self {
            Self::Identity => x,
            Self::HeadingResidual { axes, .. } => Self::rotate_in(axes, x),
        }
    }

    /// The global offset (IMM units) of output `y` at future step `step`.
    fn offset(&self, step: usize, y: [f64; 2]) -> [f64; 2] {
        match *self {
            Self::Identity => y,
            Self::HeadingResidual {
                axes: [c, s],
                velocity: [vx, vy],
            } => {
                let n = (step + 1) as f64;
                let (x, y) = (y[0] + n * vx, y[1] + n * vy);
                [c * x - s * y, s * x + c * y]
            }
        }
    }
}

impl PreparedTarget {
    /// The trajectories from scene-normalised outputs `[samples, horizon, 2]`
    /// in IMM units.
    pub(crate) fn trajectories(
        &self,
        samples: usize,
        horizon: usize,
        scene_norm: &[f64],
    ) -> Trajectories {
        Trajectories {
            samples,
            horizon,
            origin: self.origin.map(|o| o * METRES_PER_IMM_UNIT),
            offsets: scene_norm
                .chunks_exact(2)
                .enumerate()
                .map(|(i, y)| {
                    self.frame
                        .offset(i % horizon, [y[0], y[1]])
                        .map(|v| v * METRES_PER_IMM_UNIT)
                })
                .collect(),
        }
    }

    fn new(config: &ImmConfig, index: usize, target: &ImmTarget) -> Result<Self, ImmError> {
        if target.history.len() != config.history_len {
            return Err(ImmError::HistoryLength {
                target: index,
                expected: config.history_len,
                found: target.history.len(),
            });
        }
        let finite =
            target.heading.is_finite() && target.history.iter().flatten().all(|v| v.is_finite());
        if !finite {
            return Err(ImmError::NonFinite { target: index });
        }
        let p: Vec<[f32; 2]> = target
            .history
            .iter()
            .map(|c| c.map(|v| (v / METRES_PER_IMM_UNIT) as f32))
            .collect();
        let o = p[p.len() - 1];
        let yaw = f64::from(target.heading as f32);
        let axes = [yaw.cos(), yaw.sin()];
        let diff = |a: [f32; 2], b: [f32; 2]| [f64::from(a[0] - b[0]), f64::from(a[1] - b[1])];
        let (heading_vec, frame) = match config.frame {
            ImmFrame::Released => (axes, FrameMap::Identity),
            ImmFrame::HeadingResidual => {
                let velocity = FrameMap::rotate_in(axes, diff(o, p[p.len() - 2]));
                ([1.0, 0.0], FrameMap::HeadingResidual { axes, velocity })
            }
        };
        let mut features = Vec::with_capacity(p.len() * PAST_FEATURES);
        for t in 0..p.len() {
            // v̄ = [v_1, v_1, v_2, …]: the first velocity is duplicated.
            let v = diff(p[t.max(1)], p[t.max(1) - 1]);
            features.extend(frame.inward(diff(p[t], o)));
            features.extend(frame.inward(v));
            features.extend(heading_vec);
        }
        Ok(Self {
            features,
            heading_vec,
            origin: o.map(f64::from),
            frame,
        })
    }
}

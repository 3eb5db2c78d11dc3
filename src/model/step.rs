//! `record → run → read`, named once: a model step ([`GpuStep`]) records
//! its tensors and passes into a [`ProgramBuilder`], the host writes its
//! inputs into the built [`Program`], the program runs, and the step reads
//! its outputs back. Steps share a program where a frame runs several of
//! them in one submit (the tracker's frame: Stage 1 and the IMM); a
//! [`Standalone`] runs one step in a program of its own.

use crate::gpu::{Gpu, GpuError, Profile, Program, ProgramBuilder};

/// A model step recorded into a GPU program.
pub trait GpuStep: Sized {
    /// What the step is recorded from: its weights and sizes.
    type Spec<'s>;
    /// One run's inputs.
    type Input<'a>;
    /// What [`write`](Self::write) keeps for [`read`](Self::read).
    type Pending;
    /// One run's outputs.
    type Output;
    /// What went wrong while writing, running or reading.
    type Error: From<GpuError>;

    /// Appends the step's tensors and passes to `b`; the result names them.
    fn record(b: &mut ProgramBuilder, spec: Self::Spec<'_>) -> Result<Self, GpuError>;

    /// Uploads one run's inputs into `p`, a program holding this step.
    fn write(&self, p: &Program, input: Self::Input<'_>) -> Result<Self::Pending, Self::Error>;

    /// Reads one run's outputs from `p` after it ran.
    fn read(&self, p: &Program, pending: Self::Pending) -> Result<Self::Output, Self::Error>;
}

/// One [`GpuStep`] in a program of its own: built once (buffers, pipelines
/// and weights), then [`run`](Self::run) as often as needed.
pub struct Standalone<'g, S> {
    program: Program<'g>,
    step: S,
}

impl<'g, S: GpuStep> Standalone<'g, S> {
    /// Records the step of `spec` alone and builds its program.
    pub fn new(gpu: &'g Gpu, spec: S::Spec<'_>) -> Result<Self, GpuError> {
        let mut b = ProgramBuilder::new(gpu);
        let step = S::record(&mut b, spec)?;
        Ok(Self {
            program: b.build()?,
            step,
        })
    }

    /// Writes `input`, runs the program (one submit) and reads the outputs.
    pub fn run(&mut self, input: S::Input<'_>) -> Result<S::Output, S::Error> {
        let pending = self.step.write(&self.program, input)?;
        self.finish(pending)
    }

    /// Runs the program on inputs already written to it (by one of the
    /// step's own writers, which returned `pending`) and reads the outputs.
    pub fn finish(&mut self, pending: S::Pending) -> Result<S::Output, S::Error> {
        self.program.run()?;
        self.step.read(&self.program, pending)
    }

    /// The recorded step (its tensor ids and sizes).
    pub fn step(&self) -> &S {
        &self.step
    }

    /// The built program, e.g. to read a tensor the step read back.
    pub fn program(&self) -> &Program<'g> {
        &self.program
    }

    /// GPU time per pass of the last run, where the adapter has timestamps.
    pub fn profile(&self) -> Option<&Profile> {
        self.program.profile()
    }

    /// Bytes of GPU memory the program holds.
    pub fn allocated_bytes(&self) -> u64 {
        self.program.allocated_bytes()
    }

    /// Dispatches one run records.
    pub fn dispatch_count(&self) -> usize {
        self.program.dispatch_count()
    }
}

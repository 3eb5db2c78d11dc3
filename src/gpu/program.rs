//! Programs: a fixed list of compute steps over preallocated tensors.

use super::{Gpu, GpuError, Profile};
use bytemuck::Pod;
use std::time::Instant;

/// Handle of a tensor (a storage buffer of 4-byte elements) in a program.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct TensorId(usize);

/// How a step's workgroup count is given.
#[derive(Clone, Copy, Debug)]
pub enum Dispatch {
    /// A workgroup count fixed when the program is built.
    Direct([u32; 3]),
    /// Three u32 workgroup counts written on the GPU into `args` at element `offset`.
    Indirect {
        /// Tensor holding the arguments.
        args: TensorId,
        /// Element offset of the first of the three counts.
        offset: u32,
    },
}

/// What one run of a program records, per run: the numbers a change to a
/// model's steps shows in review (`tests/kernels/dispatch_count.rs` pins them for
/// the tracker's frame).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DispatchCounts {
    /// Dispatches the program records (one per step).
    pub dispatches: usize,
    /// Of them, indirect ones ([`Dispatch::Indirect`]).
    pub indirect: usize,
    /// Distinct compute pipelines the steps bind.
    pub pipelines: usize,
    /// Dispatches wgpu adds: one validation dispatch before each indirect
    /// one where the device validates them ([`Gpu::validates_indirect`]),
    /// else none.
    pub wgpu_validation: usize,
    /// Timestamp writes: one before the first step and one after every
    /// step where the device writes timestamps ([`Gpu::timestamps`]), else none.
    pub timestamp_writes: usize,
}

/// Host time of a program's last [`Program::run`], in milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunTimes {
    /// Recording every step into the pass, the read-back copies, and
    /// finishing the command buffer.
    pub record_ms: f64,
    /// `Queue::submit` of that command buffer.
    pub submit_ms: f64,
}

struct TensorDesc {
    label: String,
    len: usize,
    init: Option<Vec<u8>>,
}

struct StepDesc {
    label: &'static str,
    pipeline: wgpu::ComputePipeline,
    params: Vec<u8>,
    bindings: Vec<TensorId>,
    dispatch: Dispatch,
}

/// Collects tensors and steps; [`ProgramBuilder::build`] allocates everything once.
pub struct ProgramBuilder<'g> {
    gpu: &'g Gpu,
    tensors: Vec<TensorDesc>,
    steps: Vec<StepDesc>,
    readback: Vec<TensorId>,
    scope: Option<&'static str>,
    absent: Option<TensorId>,
}

impl<'g> ProgramBuilder<'g> {
    /// An empty program on `gpu`.
    pub fn new(gpu: &'g Gpu) -> Self {
        Self {
            gpu,
            tensors: Vec::new(),
            steps: Vec::new(),
            readback: Vec::new(),
            scope: None,
            absent: None,
        }
    }

    /// Names the steps added from now on (for the profile), e.g. `"fuser"`;
    /// `None` goes back to naming each step after its op.
    pub fn scope(&mut self, name: Option<&'static str>) {
        self.scope = name;
    }

    /// Label of a declared tensor.
    pub fn label(&self, t: TensorId) -> &str {
        &self.tensors[t.0].label
    }

    /// The device this program is built for.
    pub fn gpu(&self) -> &'g Gpu {
        self.gpu
    }

    /// Declares a tensor of `len` 4-byte elements (f32 or u32).
    pub fn tensor(&mut self, label: impl Into<String>, len: usize) -> TensorId {
        self.tensors.push(TensorDesc {
            label: label.into(),
            len: len.max(1),
            init: None,
        });
        TensorId(self.tensors.len() - 1)
    }

    /// Declares a tensor holding `data` from the start (weights, tables):
    /// uploaded once, when the program is built.
    pub fn constant<T: Pod>(&mut self, label: impl Into<String>, data: &[T]) -> TensorId {
        let bytes: Vec<u8> = bytemuck::cast_slice(data).to_vec();
        self.tensors.push(TensorDesc {
            label: label.into(),
            len: bytes.len().div_ceil(4).max(1),
            init: Some(bytes),
        });
        TensorId(self.tensors.len() - 1)
    }

    /// The program's one placeholder tensor (1 element, zero), bound in a
    /// kernel's optional input slot when the step has no such input; the
    /// kernel's parameters then say so and its shader never reads it.
    /// Declared on first use.
    pub fn absent(&mut self) -> TensorId {
        if let Some(t) = self.absent {
            return t;
        }
        let t = self.constant("absent", &[0u32]);
        self.absent = Some(t);
        t
    }

    /// Whether `t` is the placeholder of [`ProgramBuilder::absent`].
    pub fn is_absent(&self, t: TensorId) -> bool {
        self.absent == Some(t)
    }

    /// Number of elements of a declared tensor.
    pub fn len(&self, t: TensorId) -> usize {
        self.tensors[t.0].len
    }

    /// Number of steps appended so far.
    pub fn step_count(&self) -> usize {
        self.steps.len()
    }

    /// Marks a tensor to be copied back to the host at the end of every run.
    pub fn read_back(&mut self, t: TensorId) {
        if !self.readback.contains(&t) {
            self.readback.push(t);
        }
    }

    /// Appends a step: `pipeline` bound with `params` at binding 0 (a
    /// read-only storage slice of the program's one parameter buffer; skipped
    /// when empty) and `bindings` as storage buffers at bindings 1.., in group 0.
    pub fn step(
        &mut self,
        label: &'static str,
        pipeline: wgpu::ComputePipeline,
        params: &[u8],
        bindings: &[TensorId],
        dispatch: Dispatch,
    ) {
        self.steps.push(StepDesc {
            label: self.scope.unwrap_or(label),
            pipeline,
            params: params.to_vec(),
            bindings: bindings.to_vec(),
            dispatch,
        });
    }

    /// Allocates all buffers at their declared size, writes the parameters
    /// and creates the bind groups. A tensor over the adapter's binding size
    /// or a fixed workgroup count over its dispatch limit is a typed error,
    /// and so is anything wgpu rejects ([`GpuError::Device`]).
    ///
    /// The parameters live in a read-only storage buffer, not a uniform one.
    /// With uniforms, lavapipe (Mesa 22.3) grew the host heap by about 690 KB
    /// at every dispatch of a sparse conv whose channel loop ran 1 to 6 times
    /// (not 7 or more), whatever the number of sites, and freed it only at
    /// teardown; reading the same loop bound from a storage buffer stopped
    /// it. This fits lavapipe's inlining of uniform values that bound loops
    /// (a specialised shader compiled per dispatch when unrolling shrinks it
    /// enough); storage values are never inlined, so every step runs the
    /// pipeline compiled once.
    pub fn build(self) -> Result<Program<'g>, GpuError> {
        let device = &self.gpu.device;
        let usage = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::INDIRECT;
        let limit = device.limits().max_compute_workgroups_per_dimension;
        for s in &self.steps {
            if let Dispatch::Direct(groups) = s.dispatch
                && groups.iter().any(|&g| g > limit)
            {
                return Err(GpuError::Dispatch {
                    step: s.label,
                    groups,
                    limit,
                });
            }
        }
        let max_binding = device.limits().max_storage_buffer_binding_size;
        let mut buffers = Vec::with_capacity(self.tensors.len());
        for t in &self.tensors {
            let size = (t.len * 4) as u64;
            if size > max_binding {
                return Err(GpuError::Shape {
                    tensor: t.label.clone(),
                    message: format!(
                        "{size} bytes exceed the adapter's binding limit {max_binding}"
                    ),
                });
            }
            let buffer = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(&t.label),
                size,
                usage,
                mapped_at_creation: false,
            });
            if let Some(init) = &t.init {
                self.gpu.queue.write_buffer(&buffer, 0, init);
            }
            buffers.push(buffer);
        }
        let align = device.limits().min_storage_buffer_offset_alignment as usize;
        let mut param_bytes = Vec::new();
        let mut offsets = Vec::with_capacity(self.steps.len());
        for s in &self.steps {
            offsets.push(param_bytes.len());
            param_bytes.extend_from_slice(&s.params);
            param_bytes.resize(param_bytes.len().next_multiple_of(align), 0);
        }
        let param_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("params"),
            size: param_bytes.len().max(align) as u64,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.gpu.queue.write_buffer(&param_buffer, 0, &param_bytes);
        let mut steps = Vec::with_capacity(self.steps.len());
        for (s, &off) in self.steps.into_iter().zip(&offsets) {
            let mut entries = Vec::new();
            if !s.params.is_empty() {
                entries.push(wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: &param_buffer,
                        offset: off as u64,
                        size: wgpu::BufferSize::new(s.params.len() as u64),
                    }),
                });
            }
            for (i, t) in s.bindings.iter().enumerate() {
                entries.push(wgpu::BindGroupEntry {
                    binding: i as u32 + 1,
                    resource: buffers[t.0].as_entire_binding(),
                });
            }
            let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(s.label),
                layout: &s.pipeline.get_bind_group_layout(0),
                entries: &entries,
            });
            steps.push(Step {
                label: s.label,
                pipeline: s.pipeline,
                bind_group,
                dispatch: s.dispatch,
            });
        }
        let mut staging_offsets = Vec::new();
        let mut staging_len = 0u64;
        for t in &self.readback {
            staging_offsets.push(staging_len);
            staging_len += buffers[t.0].size();
        }
        let queries = if self.gpu.timestamps && !steps.is_empty() {
            let count = steps.len() as u32 + 1;
            let set = device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count,
            });
            let resolve = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamps resolve"),
                size: count as u64 * 8,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            let offset = staging_len.next_multiple_of(8);
            staging_len = offset + count as u64 * 8;
            Some(Queries {
                set,
                resolve,
                staging_offset: offset,
                count,
            })
        } else {
            None
        };
        let staging = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: staging_len.max(8),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let host = self
            .readback
            .iter()
            .map(|t| vec![0u8; buffers[t.0].size() as usize])
            .collect();
        self.gpu.take_device_error()?;
        Ok(Program {
            gpu: self.gpu,
            tensors: self.tensors,
            buffers,
            _params: param_buffer,
            steps,
            readback: self.readback,
            staging,
            staging_offsets,
            host,
            queries,
            profile: None,
            times: RunTimes::default(),
        })
    }
}

struct Step {
    label: &'static str,
    pipeline: wgpu::ComputePipeline,
    bind_group: wgpu::BindGroup,
    dispatch: Dispatch,
}

struct Queries {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    staging_offset: u64,
    count: u32,
}

/// A compiled program: every buffer, bind group and pipeline exists already;
/// [`Program::run`] only records, submits and reads back.
pub struct Program<'g> {
    gpu: &'g Gpu,
    tensors: Vec<TensorDesc>,
    buffers: Vec<wgpu::Buffer>,
    _params: wgpu::Buffer,
    steps: Vec<Step>,
    readback: Vec<TensorId>,
    staging: wgpu::Buffer,
    staging_offsets: Vec<u64>,
    host: Vec<Vec<u8>>,
    queries: Option<Queries>,
    profile: Option<Profile>,
    times: RunTimes,
}

impl Program<'_> {
    /// Uploads `data` to the start of tensor `t` (queued; applied at the next run).
    pub fn write<T: Pod>(&self, t: TensorId, data: &[T]) -> Result<(), GpuError> {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        let desc = &self.tensors[t.0];
        if bytes.len() > desc.len * 4 || !bytes.len().is_multiple_of(4) {
            return Err(GpuError::Shape {
                tensor: desc.label.clone(),
                message: format!("{} bytes do not fit {} elements", bytes.len(), desc.len),
            });
        }
        if !bytes.is_empty() {
            self.gpu.queue.write_buffer(&self.buffers[t.0], 0, bytes);
        }
        Ok(())
    }

    /// Records every step into one compute pass of one encoder, submits once,
    /// and copies the read-back tensors (and timestamps) to the host.
    pub fn run(&mut self) -> Result<(), GpuError> {
        let start = Instant::now();
        let device = &self.gpu.device;
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("frame"),
        });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("frame"),
                timestamp_writes: None,
            });
            if let Some(q) = &self.queries {
                pass.write_timestamp(&q.set, 0);
            }
            for (i, s) in self.steps.iter().enumerate() {
                pass.set_pipeline(&s.pipeline);
                pass.set_bind_group(0, &s.bind_group, &[]);
                match s.dispatch {
                    Dispatch::Direct([x, y, z]) => pass.dispatch_workgroups(x, y, z),
                    Dispatch::Indirect { args, offset } => {
                        pass.dispatch_workgroups_indirect(&self.buffers[args.0], offset as u64 * 4)
                    }
                }
                if let Some(q) = &self.queries {
                    pass.write_timestamp(&q.set, i as u32 + 1);
                }
            }
        }
        for (t, &off) in self.readback.iter().zip(&self.staging_offsets) {
            let b = &self.buffers[t.0];
            encoder.copy_buffer_to_buffer(b, 0, &self.staging, off, b.size());
        }
        if let Some(q) = &self.queries {
            encoder.resolve_query_set(&q.set, 0..q.count, &q.resolve, 0);
            encoder.copy_buffer_to_buffer(
                &q.resolve,
                0,
                &self.staging,
                q.staging_offset,
                q.count as u64 * 8,
            );
        }
        let slice = self.staging.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        encoder.map_buffer_on_submit(&self.staging, wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        let commands = encoder.finish();
        let recorded = Instant::now();
        let index = self.gpu.queue.submit([commands]);
        let submitted = Instant::now();
        self.times = RunTimes {
            record_ms: (recorded - start).as_secs_f64() * 1e3,
            submit_ms: (submitted - recorded).as_secs_f64() * 1e3,
        };
        device.poll(wgpu::PollType::Wait {
            submission_index: Some(index),
            timeout: None,
        })?;
        self.gpu.take_device_error()?;
        rx.recv()
            .map_err(|e| GpuError::Readback(e.to_string()))?
            .map_err(|e| GpuError::Readback(e.to_string()))?;
        {
            let view = slice
                .get_mapped_range()
                .map_err(|e| GpuError::Readback(e.to_string()))?;
            for (h, &off) in self.host.iter_mut().zip(&self.staging_offsets) {
                let n = h.len();
                h.copy_from_slice(&view[off as usize..off as usize + n]);
            }
            if let Some(q) = &self.queries {
                let at = q.staging_offset as usize;
                let ticks: &[u64] = bytemuck::cast_slice(&view[at..at + q.count as usize * 8]);
                let labels: Vec<&str> = self.steps.iter().map(|s| s.label).collect();
                self.profile = Some(Profile::from_ticks(
                    &labels,
                    ticks,
                    self.gpu.queue.get_timestamp_period(),
                ));
            }
        }
        self.staging.unmap();
        Ok(())
    }

    /// The last run's copy of a read-back tensor, as elements of `T`.
    ///
    /// Panics if `t` was not marked with [`ProgramBuilder::read_back`]: that
    /// is a programming error, not bad input.
    pub fn read<T: Pod>(&self, t: TensorId) -> &[T] {
        let i = self
            .readback
            .iter()
            .position(|&r| r == t)
            .expect("tensor was not marked for read-back");
        bytemuck::cast_slice(&self.host[i])
    }

    /// GPU time per pass of the last run, where the device writes
    /// timestamps ([`Gpu::timestamps`]).
    pub fn profile(&self) -> Option<&Profile> {
        self.profile.as_ref()
    }

    /// Host time of the last run's recording and submit.
    pub fn last_run(&self) -> RunTimes {
        self.times
    }

    /// Number of dispatches one run records.
    pub fn dispatch_count(&self) -> usize {
        self.steps.len()
    }

    /// What one run records: dispatches, indirect ones, distinct pipelines,
    /// wgpu's validation dispatches and timestamp writes.
    pub fn counts(&self) -> DispatchCounts {
        let indirect = self
            .steps
            .iter()
            .filter(|s| matches!(s.dispatch, Dispatch::Indirect { .. }))
            .count();
        let mut pipelines: Vec<&wgpu::ComputePipeline> =
            self.steps.iter().map(|s| &s.pipeline).collect();
        pipelines.sort_unstable();
        pipelines.dedup();
        DispatchCounts {
            dispatches: self.steps.len(),
            indirect,
            pipelines: pipelines.len(),
            wgpu_validation: if self.gpu.validates_indirect() {
                indirect
            } else {
                0
            },
            timestamp_writes: self.queries.as_ref().map_or(0, |q| q.count as usize),
        }
    }

    /// Bytes of GPU memory this program allocated (tensors and staging).
    pub fn allocated_bytes(&self) -> u64 {
        self.buffers.iter().map(|b| b.size()).sum::<u64>() + self.staging.size()
    }
}

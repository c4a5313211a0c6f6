//! GPU backend of raysplit: analytic ray splitting (Simpson-n and adaptive) and constant
//! stepping as WGSL compute kernels on wgpu, one thread per ray, in f32.
//!
//! The host does what needs f64: each ray is mapped to grid space and moved to its box entry
//! exactly as the CPU does ([`raysplit::grid_ray`]), and the macro-block emptiness is decided on
//! the CPU's f64 min/max grid. The kernels (`raysplit.wgsl`) port the CPU integrators line by
//! line: the stable cell walk with exact block skipping, the per-cell cubic, split points in ray
//! order on monotone pieces, exact optical depth, emission by parts, early termination. The
//! volume lives in a 3-D `r32float` texture read with `textureLoad` and interpolated by hand
//! (never hardware filtering); the TF and the block grid live in storage buffers. Work is cut into
//! tiles, one submission each, so no single submission runs long enough to trip a driver's
//! watchdog.

mod layout;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc, OnceLock};

use raysplit::camera::Camera;
use raysplit::integrate::{Emission, Quadrature};
use raysplit::render::{Image, Method, RenderControl, RenderOptions};
use raysplit::tf::TransferFunction;
use raysplit::volume::{Volume, VolumeData, Voxel};
use wgpu::util::DeviceExt;

pub use layout::{GpuInterval, Params, RayState, NO_RAY};

/// The WGSL source of both kernels.
pub const SHADER: &str = include_str!("raysplit.wgsl");

/// Threads per workgroup (`@workgroup_size` in the shader).
pub const WORKGROUP: u32 = 64;

/// Rays uploaded at once: 32 bytes each, so a chunk's ray buffer stays at 32 MiB, well under
/// the 128 MiB a storage binding may always hold.
const CHUNK_RAYS: usize = 1 << 20;

/// Everything the GPU backend can refuse.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    /// A bad argument, as the CPU renderer reports it.
    #[error(transparent)]
    Core(#[from] raysplit::Error),
    /// No usable adapter (no Vulkan/Metal/DX12 driver, or none matching the request).
    #[error("no GPU adapter: {0}")]
    NoAdapter(String),
    /// The request exceeds what the device allows.
    #[error("{what} is {value}, above the device limit {limit} ({adapter})")]
    Limit {
        /// The quantity.
        what: String,
        /// Its value.
        value: String,
        /// The device's limit.
        limit: String,
        /// The adapter's name.
        adapter: String,
    },
    /// An option the GPU backend does not implement.
    #[error("invalid {field}: {reason}")]
    Unsupported {
        /// The option as the public API spells it.
        field: String,
        /// Why.
        reason: String,
    },
    /// The device failed (lost, out of memory while rendering, a driver error).
    #[error("GPU device error: {0}")]
    Device(String),
}

/// Result with [`GpuError`].
pub type Result<T> = std::result::Result<T, GpuError>;

fn unsupported(field: &str, reason: impl Into<String>) -> GpuError {
    GpuError::Unsupported { field: field.into(), reason: reason.into() }
}

/// A wgpu device with the two compute pipelines.
pub struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    limits: wgpu::Limits,
    layout: wgpu::BindGroupLayout,
    split_simpson: wgpu::ComputePipeline,
    split_adaptive: wgpu::ComputePipeline,
    stepping: wgpu::ComputePipeline,
    /// Cells (split) and samples (stepping) per ray and pass.
    budget: (u32, u32),
    /// Rays per second each pipeline (Simpson, adaptive, stepping) last managed, as f64 bits
    /// (0: not yet run): sizes the next render's first tile.
    rate: [AtomicU64; 3],
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gpu").field("adapter", &self.adapter_name()).finish()
    }
}

static SHARED: OnceLock<std::result::Result<Arc<Gpu>, String>> = OnceLock::new();

/// Keeps driver chatter out of the user's terminal while adapters are enumerated: on a
/// headless machine Mesa's Vulkan device-selection layer asks libwayland for a display, and
/// libwayland prints "error: XDG_RUNTIME_DIR is invalid or not set" to the process's stderr.
/// Only when that can happen (no usable `XDG_RUNTIME_DIR`) and `RAYSPLIT_LOG` is not set is
/// file descriptor 2 pointed at /dev/null, for that moment only; errors still come back as values.
struct QuietStderr {
    #[cfg(unix)]
    saved: Option<std::os::fd::OwnedFd>,
}

impl QuietStderr {
    fn new() -> Self {
        #[cfg(unix)]
        {
            use std::os::fd::AsFd;
            let runtime_dir_ok = std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| std::path::Path::new(&d).is_dir());
            if runtime_dir_ok || std::env::var_os("RAYSPLIT_LOG").is_some() {
                return QuietStderr { saved: None };
            }
            let saved = std::io::stderr().as_fd().try_clone_to_owned().ok();
            let silenced = saved.is_some()
                && std::fs::OpenOptions::new()
                    .write(true)
                    .open("/dev/null")
                    .is_ok_and(|null| rustix::stdio::dup2_stderr(&null).is_ok());
            QuietStderr { saved: if silenced { saved } else { None } }
        }
        #[cfg(not(unix))]
        QuietStderr {}
    }
}

impl Drop for QuietStderr {
    fn drop(&mut self) {
        #[cfg(unix)]
        if let Some(fd) = self.saved.take() {
            // Restoring can only fail if fd 2 was closed under us; nothing better to do then.
            let _ = rustix::stdio::dup2_stderr(&fd);
        }
    }
}

impl Gpu {
    /// The process-wide device, created on first use (adapter discovery and shader compilation
    /// take a moment; every later call reuses them).
    pub fn shared() -> Result<Arc<Gpu>> {
        SHARED
            .get_or_init(|| {
                Gpu::new().map(Arc::new).map_err(|e| match e {
                    GpuError::NoAdapter(m) => m,
                    e => e.to_string(),
                })
            })
            .clone()
            .map_err(GpuError::NoAdapter)
    }

    /// Opens a device: Vulkan, Metal or DX12 (or what `WGPU_BACKEND` names), the high-performance
    /// adapter unless `RAYSPLIT_GPU_ADAPTER` names part of another's name.
    pub fn new() -> Result<Gpu> {
        let quiet = QuietStderr::new();
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        if std::env::var_os("WGPU_BACKEND").is_none() {
            desc.backends = wgpu::Backends::PRIMARY;
        }
        let instance = wgpu::Instance::new(desc);
        let adapter = match std::env::var("RAYSPLIT_GPU_ADAPTER") {
            Ok(want) => {
                let all = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
                let names: Vec<String> = all.iter().map(|a| a.get_info().name).collect();
                all.into_iter().find(|a| a.get_info().name.to_lowercase().contains(&want.to_lowercase())).ok_or_else(
                    || {
                        GpuError::NoAdapter(format!(
                            "RAYSPLIT_GPU_ADAPTER={want:?} matches none of the adapters {names:?}"
                        ))
                    },
                )?
            }
            Err(_) => pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                ..Default::default()
            }))
            .map_err(|e| {
                GpuError::NoAdapter(format!(
                    "{e} (install a Vulkan driver, e.g. Mesa's lavapipe: apt-get install mesa-vulkan-drivers libvulkan1)"
                ))
            })?,
        };
        drop(quiet);
        let info = adapter.get_info();
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("raysplit"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| GpuError::NoAdapter(format!("{}: {e}", info.name)))?;
        // wgpu's default reaction to an error nothing captured is a panic; every operation of a
        // render runs inside error scopes (`run`), so anything left is reported, not fatal.
        device.on_uncaptured_error(Arc::new(|e| eprintln!("raysplit: GPU error: {e}")));
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("raysplit.wgsl"),
            source: wgpu::ShaderSource::Wgsl(SHADER.into()),
        });
        let storage = |binding: u32, read_only: bool| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("raysplit"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: false },
                        view_dimension: wgpu::TextureViewDimension::D3,
                        multisampled: false,
                    },
                    count: None,
                },
                storage(2, true),
                storage(3, true),
                storage(4, true),
                storage(5, true),
                storage(6, false),
                storage(7, false),
                storage(8, false),
            ],
        });
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("raysplit"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = |entry: &str, quadrature: f64| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&pl),
                module: &module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &[("QUADRATURE", quadrature)],
                    ..Default::default()
                },
                cache: None,
            })
        };
        let split_simpson = pipeline("split_main", 0.0);
        let split_adaptive = pipeline("split_main", 1.0);
        let stepping = pipeline("stepping_main", 1.0);
        // Mesa's llvmpipe (lavapipe, a CPU adapter) ends any loop nest after 65535 iterations:
        // there rays go in passes of a bounded number of cells or samples. Other devices take
        // a ray in one pass (tiles keep submissions short).
        let budget = if info.device_type == wgpu::DeviceType::Cpu { CPU_PASS_BUDGET } else { (u32::MAX, u32::MAX) };
        Ok(Gpu {
            device,
            queue,
            info,
            limits,
            layout,
            split_simpson,
            split_adaptive,
            stepping,
            budget,
            rate: Default::default(),
        })
    }

    /// The adapter's name and backend, e.g. `"llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)"`.
    pub fn adapter_name(&self) -> String {
        format!("{} ({:?})", self.info.name, self.info.backend)
    }

    /// This device with another pass budget: `cells` per ray and pass for split, `samples` for
    /// stepping. Images do not depend on it (bit for bit, tested); it exists to test that.
    pub fn with_pass_budget(cells: u32, samples: u32) -> Result<Gpu> {
        let mut g = Gpu::new()?;
        g.budget = (cells.max(1), samples.max(1));
        Ok(g)
    }

    /// The longest volume side the device takes (its largest 3-D texture).
    pub fn max_volume_side(&self) -> usize {
        self.limits.max_texture_dimension_3d as usize
    }

    /// The adapter's description.
    pub fn info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }

    fn limit(&self, what: &str, value: impl ToString, limit: impl ToString) -> GpuError {
        GpuError::Limit {
            what: what.into(),
            value: value.to_string(),
            limit: limit.to_string(),
            adapter: self.adapter_name(),
        }
    }

    /// Uploads a volume into a 3-D `r32float` texture (values in data units; u8/u16/i16 are
    /// exact in f32, f64 rounds). Errors name the limit a too-large volume exceeds.
    pub fn upload(&self, vol: &Volume) -> Result<GpuVolume> {
        let [nx, ny, nz] = vol.dims();
        let (lo, hi) = vol.value_range();
        if lo <= -1e38 || hi >= 3.4e38 {
            return Err(unsupported(
                "volume.data",
                format!("values {lo:e} … {hi:e}: the GPU backend takes values in (−1e38, 3.4e38); use backend='cpu'"),
            ));
        }
        let max3d = self.limits.max_texture_dimension_3d as usize;
        for (axis, n) in [("x", nx), ("y", ny), ("z", nz)] {
            if n > max3d {
                return Err(self.limit(
                    &format!("volume size along {axis}"),
                    n,
                    format!("{max3d} (max 3-D texture side)"),
                ));
            }
        }
        let bytes = (nx * ny * nz * 4) as u64;
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let texture = self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("volume"),
            size: wgpu::Extent3d { width: nx as u32, height: ny as u32, depth_or_array_layers: nz as u32 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D3,
            format: wgpu::TextureFormat::R32Float,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(self.limit("volume memory", format!("{bytes} bytes as f32 ({e})"), "free device memory"));
        }
        // Upload in slabs of whole z-slices (~64 MiB) so the staging copy stays small.
        let slice = nx * ny;
        let per_slab = (64 << 20) / (4 * slice).max(1);
        let per_slab = per_slab.clamp(1, nz);
        let mut z = 0;
        while z < nz {
            let n = per_slab.min(nz - z);
            let vals = to_f32(vol.data(), z * slice, (z + n) * slice);
            self.queue.write_texture(
                wgpu::TexelCopyTextureInfo {
                    texture: &texture,
                    mip_level: 0,
                    origin: wgpu::Origin3d { x: 0, y: 0, z: z as u32 },
                    aspect: wgpu::TextureAspect::All,
                },
                bytemuck::cast_slice(&vals),
                wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(4 * nx as u32),
                    rows_per_image: Some(ny as u32),
                },
                wgpu::Extent3d { width: nx as u32, height: ny as u32, depth_or_array_layers: n as u32 },
            );
            z += n;
        }
        let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
        Ok(GpuVolume { dims: vol.dims(), view, _texture: texture, bytes })
    }

    /// Renders `vol` through `cam` (uploading the volume first): float32 premultiplied linear
    /// RGBA, row 0 at the top, as [`raysplit::render()`].
    pub fn render(
        &self,
        vol: &Volume,
        tf: &TransferFunction,
        cam: &Camera,
        opts: &RenderOptions,
        ctrl: &RenderControl<'_>,
    ) -> Result<Image> {
        check_scene(opts, vol)?;
        let gv = self.upload(vol)?;
        self.frame(&gv, vol, tf, cam, opts, ctrl)
    }

    /// [`Gpu::render`] with the volume already on the device (`gv` uploaded from `vol`): what an
    /// interactive viewer does per frame.
    pub fn render_uploaded(
        &self,
        gv: &GpuVolume,
        vol: &Volume,
        tf: &TransferFunction,
        cam: &Camera,
        opts: &RenderOptions,
        ctrl: &RenderControl<'_>,
    ) -> Result<Image> {
        check_scene(opts, vol)?;
        self.frame(gv, vol, tf, cam, opts, ctrl)
    }

    /// One image from a resident volume, options checked.
    fn frame(
        &self,
        gv: &GpuVolume,
        vol: &Volume,
        tf: &TransferFunction,
        cam: &Camera,
        opts: &RenderOptions,
        ctrl: &RenderControl<'_>,
    ) -> Result<Image> {
        let w = cam.width();
        let rays = |i: usize| cam.ray(i % w, i / w);
        let out = self.run(gv, vol, tf, opts, ctrl, w * cam.height(), &rays, None)?;
        Ok(Image { width: w, height: cam.height(), data: out.into_iter().flatten().collect() })
    }

    /// Integrates arbitrary world-space rays (`t ≥ 0` from each origin; directions need not be
    /// unit length), as [`raysplit::integrate_rays`]; f32 results widened to f64.
    pub fn integrate_rays(
        &self,
        vol: &Volume,
        tf: &TransferFunction,
        origins: &[[f64; 3]],
        directions: &[[f64; 3]],
        opts: &RenderOptions,
        ctrl: &RenderControl<'_>,
    ) -> Result<Vec<[f64; 4]>> {
        raysplit::render::check_rays(origins, directions)?;
        check_scene(opts, vol)?;
        let gv = self.upload(vol)?;
        let rays = |i: usize| (origins[i], directions[i]);
        let out = self.run(&gv, vol, tf, opts, ctrl, origins.len(), &rays, None)?;
        Ok(out.into_iter().map(|p| p.map(f64::from)).collect())
    }

    /// The segments the split kernel integrates along one ray, in order (a debugging and
    /// parity aid): `[t0, t1]` in world length from the box entry, TF interval, optical depth,
    /// emission (before the transmittance in front) and the transmittance in front. At most
    /// `max` (and 2^20) are kept.
    pub fn trace_segments(
        &self,
        vol: &Volume,
        tf: &TransferFunction,
        origin: [f64; 3],
        direction: [f64; 3],
        opts: &RenderOptions,
        max: usize,
    ) -> Result<Vec<SegmentRecord>> {
        raysplit::render::check_rays(&[origin], &[direction])?;
        check_scene(opts, vol)?;
        if opts.method != Method::Split {
            return Err(unsupported("method", "segment traces exist for split only"));
        }
        let max = max.min(1 << 20);
        let gv = self.upload(vol)?;
        let rays = |_: usize| (origin, direction);
        let mut recs = Vec::new();
        self.run(&gv, vol, tf, opts, &RenderControl::default(), 1, &rays, Some((max, &mut recs)))?;
        Ok(recs)
    }

    /// [`Gpu::run_tiles`] inside error scopes: a validation error or running out of device
    /// memory becomes an error, not a panic. Options are checked by the callers
    /// ([`check_scene`]).
    fn run(
        &self,
        gv: &GpuVolume,
        vol: &Volume,
        tf: &TransferFunction,
        opts: &RenderOptions,
        ctrl: &RenderControl<'_>,
        n_rays: usize,
        rays: &(dyn Fn(usize) -> ([f64; 3], [f64; 3]) + Sync),
        debug: Option<(usize, &mut Vec<SegmentRecord>)>,
    ) -> Result<Vec<[f32; 4]>> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let invalid = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let r = self.run_tiles(gv, vol, tf, opts, ctrl, n_rays, rays, debug);
        let invalid = pollster::block_on(invalid.pop());
        let oom = pollster::block_on(oom.pop());
        if let Some(e) = oom {
            return Err(self.limit("render memory", format!("more than the device has ({e})"), "free device memory"));
        }
        if let Some(e) = invalid {
            return Err(GpuError::Device(format!("{e}")));
        }
        r
    }

    fn run_tiles(
        &self,
        gv: &GpuVolume,
        vol: &Volume,
        tf: &TransferFunction,
        opts: &RenderOptions,
        ctrl: &RenderControl<'_>,
        n_rays: usize,
        rays: &(dyn Fn(usize) -> ([f64; 3], [f64; 3]) + Sync),
        mut debug: Option<(usize, &mut Vec<SegmentRecord>)>,
    ) -> Result<Vec<[f32; 4]>> {
        if gv.dims != vol.dims() {
            return Err(unsupported("volume", "the uploaded volume does not match the one given"));
        }
        let dims = vol.dims();
        let p = opts.params::<f32>(vol.min_spacing());
        let table = tf.table::<f32>();
        let n_points = table.d.len();
        // Interval k carries how many points below d[k] have σ > 0: the exact emptiness test
        // of the kernel compares two of these counts.
        let mut positive_below = 0u32;
        let intervals: Vec<GpuInterval> = table
            .intervals
            .iter()
            .enumerate()
            .map(|(k, iv)| {
                let g = GpuInterval::new(iv, positive_below);
                if k < n_points && table.sigma[k] > 0.0 {
                    positive_below += 1;
                }
                g
            })
            .collect();
        let mg = vol.macro_grid();
        let skip = opts.skip_empty && opts.method == Method::Split;
        let blocks: Vec<u32> = if skip {
            mg.empty_blocks(&tf.table::<f64>()).into_iter().map(u32::from).collect()
        } else {
            vec![0; mg.range.len()]
        };
        let (quadrature, simpson_n) = match p.quadrature {
            Quadrature::Simpson(n) => (0, n as u32),
            Quadrature::Adaptive => (1, 2),
        };
        let mut params = Params {
            dims: [dims[0] as u32, dims[1] as u32, dims[2] as u32, n_points as u32],
            bdims: [mg.bdims[0] as u32, mg.bdims[1] as u32, mg.bdims[2] as u32, raysplit::accel::BLOCK as u32],
            n_rays: 0,
            ray_offset: 0,
            quadrature,
            simpson_n,
            // Levels of the stack-free adaptive rule: 2^12 sub-intervals of a segment resolve
            // any smooth segment integrand far below f32's resolution.
            max_depth: p.max_depth.min(GPU_ADAPTIVE_LEVELS),
            skip_empty: u32::from(skip),
            debug_ray: if debug.is_some() { 0 } else { NO_RAY },
            max_records: debug.as_ref().map_or(0, |d| d.0 as u32),
            quad_tol: p.quad_tolerance,
            ert: p.ert,
            step: p.step,
            pass_budget: 0,
            first_pass: 1,
            _pad: [0; 3],
        };
        let dev = &self.device;
        let init = |label: &str, contents: &[u8], usage: wgpu::BufferUsages| {
            dev.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents, usage })
        };
        let storage = wgpu::BufferUsages::STORAGE;
        let points_buf = init("tf points", bytemuck::cast_slice(&table.d), storage);
        let intervals_buf = init("tf intervals", bytemuck::cast_slice(&intervals), storage);
        let blocks_buf = init("blocks", bytemuck::cast_slice(&blocks), storage);
        let params_buf =
            init("params", bytemuck::bytes_of(&params), wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST);
        let n_rec = 1 + 2 * debug.as_ref().map_or(0, |d| d.0);
        let rec_bytes = (16 * n_rec) as u64;
        let records_buf = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("records"),
            size: rec_bytes,
            usage: storage | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let chunk = n_rays.clamp(1, CHUNK_RAYS);
        let max_binding = self.limits.max_storage_buffer_binding_size;
        if (32 * chunk) as u64 > max_binding {
            return Err(self.limit("ray buffer", 32 * chunk, max_binding));
        }
        let rays_buf = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("rays"),
            size: (32 * chunk) as u64,
            usage: storage | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let state_buf = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("ray state"),
            size: (std::mem::size_of::<RayState>() * chunk) as u64,
            usage: storage,
            mapped_at_creation: false,
        });
        let out_bytes = (16 * chunk) as u64;
        let out_buf = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("out"),
            size: out_bytes,
            usage: storage | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let readback = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: out_bytes + rec_bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("raysplit"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: params_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::TextureView(&gv.view) },
                wgpu::BindGroupEntry { binding: 2, resource: rays_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 3, resource: points_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 4, resource: intervals_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 5, resource: blocks_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 6, resource: out_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 7, resource: records_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 8, resource: state_buf.as_entire_binding() },
            ],
        });
        let (pipeline, which) = match (opts.method, quadrature) {
            (Method::Stepping, _) => (&self.stepping, 2),
            (_, 0) => (&self.split_simpson, 0),
            _ => (&self.split_adaptive, 1),
        };
        // Tiles: the first sized from the rate this pipeline last reached (at most 8 times an
        // estimate of this scene's work per ray), later ones from the measured time, so that
        // each submission takes about TILE_SECONDS.
        let estimate = first_tile(opts, vol);
        let rate = f64::from_bits(self.rate[which].load(Ordering::Relaxed));
        let mut tile = if rate > 0.0 {
            let n = ((rate * TILE_SECONDS) as usize).clamp(MIN_TILE, (8 * estimate).min(CHUNK_RAYS));
            n / WORKGROUP as usize * WORKGROUP as usize
        } else {
            estimate
        };
        let mut out = vec![[0f32; 4]; n_rays];
        let (origin, spacing) = (vol.origin(), vol.spacing());
        let mut done = 0usize;
        let mut start = 0usize;
        while start < n_rays {
            let end = (start + chunk).min(n_rays);
            let packed = pack_rays(start, end, rays, origin, spacing, dims);
            self.queue.write_buffer(&rays_buf, 0, bytemuck::cast_slice(&packed));
            // Passes per tile: enough for the longest ray of the chunk at this pass budget.
            let (budget, work) = match opts.method {
                Method::Stepping => {
                    let longest = packed.iter().map(|r| f64::from(r[3])).fold(0.0, f64::max);
                    (self.budget.1, longest / f64::from(p.step) + 2.0)
                }
                _ => (self.budget.0, (dims[0] + dims[1] + dims[2]) as f64),
            };
            params.pass_budget = budget;
            let passes = (work / f64::from(budget)).ceil().max(1.0) as u32;
            let mut off = 0usize;
            while off < end - start {
                if ctrl.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
                    return Err(raysplit::Error::Cancelled.into());
                }
                let n = tile.min(end - start - off);
                params.ray_offset = off as u32;
                params.n_rays = (off + n) as u32;
                let t = std::time::Instant::now();
                for pass_index in 0..passes {
                    params.first_pass = u32::from(pass_index == 0);
                    self.queue.write_buffer(&params_buf, 0, bytemuck::bytes_of(&params));
                    let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("tile") });
                    {
                        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                            label: Some("tile"),
                            timestamp_writes: None,
                        });
                        pass.set_pipeline(pipeline);
                        pass.set_bind_group(0, &bind, &[]);
                        pass.dispatch_workgroups((n as u32).div_ceil(WORKGROUP), 1, 1);
                    }
                    let idx = self.queue.submit([enc.finish()]);
                    self.wait(Some(idx))?;
                }
                let secs = t.elapsed().as_secs_f64().max(1e-6);
                if n == tile {
                    self.rate[which].store((n as f64 / secs).to_bits(), Ordering::Relaxed);
                    let scaled = (tile as f64 * (TILE_SECONDS / secs).clamp(0.25, 4.0)) as usize;
                    tile = (scaled.clamp(MIN_TILE, CHUNK_RAYS) / WORKGROUP as usize) * WORKGROUP as usize;
                }
                off += n;
                done += n;
                if let Some(cb) = ctrl.progress {
                    cb(done, n_rays);
                }
            }
            let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("readback") });
            let used = (16 * (end - start)) as u64;
            enc.copy_buffer_to_buffer(&out_buf, 0, &readback, 0, used);
            if debug.is_some() {
                enc.copy_buffer_to_buffer(&records_buf, 0, &readback, out_bytes, rec_bytes);
            }
            self.queue.submit([enc.finish()]);
            let slice = readback.slice(..);
            let (tx, rx) = mpsc::channel();
            slice.map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send(r);
            });
            self.wait(None)?;
            rx.recv()
                .map_err(|e| GpuError::Device(format!("readback never completed: {e}")))?
                .map_err(|e| GpuError::Device(format!("readback failed: {e}")))?;
            {
                let view = slice.get_mapped_range().map_err(|e| GpuError::Device(format!("readback: {e}")))?;
                let px: &[[f32; 4]] = bytemuck::cast_slice(&view[..used as usize]);
                out[start..end].copy_from_slice(px);
                if let Some((max, recs)) = debug.as_mut() {
                    let r: &[[f32; 4]] = bytemuck::cast_slice(&view[out_bytes as usize..]);
                    let count = (r[0][0] as usize).min(*max);
                    recs.extend((0..count).map(|i| SegmentRecord::from_raw(r[1 + 2 * i], r[2 + 2 * i])));
                }
            }
            readback.unmap();
            start = end;
        }
        Ok(out)
    }

    fn wait(&self, idx: Option<wgpu::SubmissionIndex>) -> Result<()> {
        self.device
            .poll(wgpu::PollType::Wait { submission_index: idx, timeout: None })
            .map(|_| ())
            .map_err(|e| GpuError::Device(e.to_string()))
    }
}

/// A volume resident on the device.
#[derive(Debug)]
pub struct GpuVolume {
    dims: [usize; 3],
    view: wgpu::TextureView,
    _texture: wgpu::Texture,
    bytes: u64,
}

impl GpuVolume {
    /// Device memory the texture takes.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }
}

/// One segment of a split trace ([`Gpu::trace_segments`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentRecord {
    /// Start, world length from the box entry.
    pub t0: f64,
    /// End.
    pub t1: f64,
    /// TF interval (0 and N are the extrapolations).
    pub interval: usize,
    /// Optical depth.
    pub tau: f64,
    /// Emission before the transmittance in front (premultiplied RGB).
    pub emission: [f64; 3],
    /// Transmittance in front of the segment.
    pub trans: f64,
}

impl SegmentRecord {
    fn from_raw(a: [f32; 4], b: [f32; 4]) -> Self {
        SegmentRecord {
            t0: a[0].into(),
            t1: a[1].into(),
            interval: a[2] as usize,
            tau: a[3].into(),
            emission: [b[0].into(), b[1].into(), b[2].into()],
            trans: b[3].into(),
        }
    }
}

/// What the GPU kernels implement; everything else is refused by name.
pub fn check_options(opts: &RenderOptions) -> Result<()> {
    opts.validate()?;
    if !matches!(opts.method, Method::Split | Method::Stepping) {
        return Err(unsupported(
            "method",
            format!(
                "{:?} is not available on the GPU backend (split and stepping are); use backend='cpu'",
                opts.method.name()
            ),
        ));
    }
    if opts.shading.is_some() {
        return Err(unsupported("shading", "not available on the GPU backend; use backend='cpu'"));
    }
    if opts.method == Method::Split && opts.emission == Emission::Direct {
        return Err(unsupported("emission", "'direct' is not available on the GPU backend (it integrates by parts)"));
    }
    Ok(())
}

/// [`check_options`] and what depends on the volume: a stepping ray must stay within
/// [`MAX_SAMPLES_PER_RAY`].
fn check_scene(opts: &RenderOptions, vol: &Volume) -> Result<()> {
    check_options(opts)?;
    if opts.method == Method::Stepping {
        // One ray is one thread, its samples run one after another: bound them so a tile
        // stays far from driver time limits. The longest ray is the box diagonal, in units
        // of the smallest spacing (what a step in voxels counts).
        let (d, sp, min) = (vol.dims(), vol.spacing(), vol.min_spacing());
        let diag = (0..3).map(|a| ((d[a] - 1) as f64 * sp[a] / min).powi(2)).sum::<f64>().sqrt();
        let samples = diag / opts.step;
        if samples > MAX_SAMPLES_PER_RAY {
            return Err(unsupported(
                "step",
                format!(
                    "{} voxels needs up to {samples:.3e} samples per ray here; the GPU backend takes at most \
                     {MAX_SAMPLES_PER_RAY:.3e} (one ray is one GPU thread); use a larger step or backend='cpu'",
                    opts.step
                ),
            ));
        }
    }
    Ok(())
}

/// Target time of one submission: far below any driver watchdog (Windows resets a GPU after
/// 2 s) and long enough that waiting between submissions costs nothing.
const TILE_SECONDS: f64 = 0.1;

/// Most stepping samples one ray (one GPU thread) may take: 2^24, well under a second per
/// thread on a current GPU.
const MAX_SAMPLES_PER_RAY: f64 = 16_777_216.0;

/// Cells (split) and samples (stepping) per ray and pass on a CPU adapter: a few thousand loop
/// iterations at most, far from llvmpipe's 65535.
const CPU_PASS_BUDGET: (u32, u32) = (64, 4096);

/// Most doublings of the GPU's adaptive Simpson rule (4097 samples).
const GPU_ADAPTIVE_LEVELS: u32 = 12;

/// Smallest tile.
const MIN_TILE: usize = 1024;

/// Rays in the first tile: about 2^27 sample-equivalents of work, a fraction of a second on a
/// software rasteriser and far less on a GPU, whatever the step; later tiles follow the
/// measured time.
fn first_tile(opts: &RenderOptions, vol: &Volume) -> usize {
    let d = vol.dims();
    let diag = ((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) as f64).sqrt();
    let per_ray = match opts.method {
        Method::Stepping => diag / opts.step,
        // Cells along the ray, each a few dozen sample-equivalents.
        _ => diag * 32.0,
    };
    let n = ((1u64 << 27) as f64 / per_ray.max(1.0)) as usize;
    (n.clamp(MIN_TILE, 1 << 16) / WORKGROUP as usize) * WORKGROUP as usize
}

/// Rays `start..end` in grid space, clipped to the box in f64: (entry, length), (direction, 0);
/// a ray that misses gets length −1.
fn pack_rays(
    start: usize,
    end: usize,
    rays: &(dyn Fn(usize) -> ([f64; 3], [f64; 3]) + Sync),
    origin: [f64; 3],
    spacing: [f64; 3],
    dims: [usize; 3],
) -> Vec<[f32; 8]> {
    use rayon::prelude::*;
    (start..end)
        .into_par_iter()
        .map(|i| {
            let (o_w, d_w) = rays(i);
            match raysplit::render::clipped_grid_ray(origin, spacing, dims, o_w, d_w) {
                #[allow(clippy::cast_possible_truncation)]
                Some((e, d, len)) => {
                    [e[0] as f32, e[1] as f32, e[2] as f32, len as f32, d[0] as f32, d[1] as f32, d[2] as f32, 0.0]
                }
                None => [0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0],
            }
        })
        .collect()
}

/// What a NaN voxel (missing data) becomes on the device: WGSL may assume there are no NaNs,
/// so the kernels recognise missing data by a finite value far below any real data
/// (`MISSING_BELOW` in the shader, −1e38): a cell with such a corner is transparent.
pub const MISSING: f32 = -3.0e38;

/// Voxels `a..b` as f32, NaN as [`MISSING`].
fn to_f32(data: &VolumeData, a: usize, b: usize) -> Vec<f32> {
    fn conv<S: Voxel>(v: &[S]) -> Vec<f32> {
        v.iter().map(|x| x.to_real::<f32>()).collect()
    }
    let mut out = match data {
        VolumeData::U8(v) => conv(&v.voxels()[a..b]),
        VolumeData::U16(v) => conv(&v.voxels()[a..b]),
        VolumeData::I16(v) => conv(&v.voxels()[a..b]),
        VolumeData::F32(v) => v.voxels()[a..b].to_vec(),
        VolumeData::F64(v) => conv(&v.voxels()[a..b]),
    };
    for x in &mut out {
        if x.is_nan() {
            *x = MISSING;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rays_are_clipped_on_the_host() {
        // Box [0, 4]³ in grid units; spacing 2 and origin 1 in world units.
        let rays = |i: usize| match i {
            0 => ([-9.0, 3.0, 3.0], [1.0, 0.0, 0.0]),  // enters at the x = 1 face
            1 => ([3.0, 3.0, 3.0], [0.0, 0.0, -2.0]),  // starts inside
            _ => ([-9.0, 3.0, 3.0], [-1.0, 0.0, 0.0]), // points away
        };
        let p = pack_rays(0, 3, &rays, [1.0; 3], [2.0; 3], [5, 5, 5]);
        assert_eq!(p[0][..4], [0.0, 1.0, 1.0, 8.0]); // entry (grid), length 8 world units
        assert_eq!(p[0][4..7], [0.5, 0.0, 0.0]); // unit world direction / spacing
        assert_eq!(p[1][..4], [1.0, 1.0, 1.0, 2.0]);
        assert_eq!(p[1][4..7], [0.0, 0.0, -0.5]);
        assert_eq!(p[2][3], -1.0);
    }

    #[test]
    fn first_tiles_shrink_with_the_work_per_ray() {
        let vol = raysplit::marschner_lobb(65, 6.0, 0.25).unwrap_or_else(|e| panic!("{e}"));
        let coarse = RenderOptions { method: Method::Stepping, step: 1.0, ..RenderOptions::default() };
        let fine = RenderOptions { step: 1e-4, ..coarse.clone() };
        let (a, b) = (first_tile(&coarse, &vol), first_tile(&fine, &vol));
        assert!(a > b && b >= MIN_TILE && a <= 1 << 16, "{a} {b}");
        assert_eq!(a % WORKGROUP as usize, 0);
    }
}

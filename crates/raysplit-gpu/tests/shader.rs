//! The WGSL source validated by naga (no device needed), and the host's `#[repr(C)]` twins
//! checked member by member against naga's layout of the shader's structs.

use naga::valid::{Capabilities, ValidationFlags, Validator};
use raysplit_gpu::{GpuInterval, Params, RayState, SHADER};

fn module() -> naga::Module {
    naga::front::wgsl::parse_str(SHADER).unwrap_or_else(|e| panic!("{}", e.emit_to_string(SHADER)))
}

#[test]
fn shader_parses_and_validates() {
    let m = module();
    Validator::new(ValidationFlags::all(), Capabilities::empty())
        .validate(&m)
        .unwrap_or_else(|e| panic!("{}", e.emit_to_string(SHADER)));
    let entries: Vec<&str> = m.entry_points.iter().map(|e| e.name.as_str()).collect();
    assert_eq!(entries, ["split_main", "stepping_main"]);
    for e in &m.entry_points {
        assert_eq!(e.workgroup_size, [raysplit_gpu::WORKGROUP, 1, 1], "{}", e.name);
    }
}

/// (name, offset) of each member and the span of WGSL struct `name`.
fn wgsl_layout(m: &naga::Module, name: &str) -> (Vec<(String, u32)>, u32) {
    for (_, ty) in m.types.iter() {
        if ty.name.as_deref() == Some(name) {
            if let naga::TypeInner::Struct { members, span } = &ty.inner {
                return (members.iter().map(|x| (x.name.clone().unwrap_or_default(), x.offset)).collect(), *span);
            }
        }
    }
    panic!("struct {name} not in the shader");
}

#[test]
fn host_structs_match_the_shader_layout() {
    let m = module();
    let (members, span) = wgsl_layout(&m, "Params");
    assert_eq!(span as usize, std::mem::size_of::<Params>());
    let host = [
        ("dims", std::mem::offset_of!(Params, dims)),
        ("bdims", std::mem::offset_of!(Params, bdims)),
        ("n_rays", std::mem::offset_of!(Params, n_rays)),
        ("ray_offset", std::mem::offset_of!(Params, ray_offset)),
        ("quadrature", std::mem::offset_of!(Params, quadrature)),
        ("simpson_n", std::mem::offset_of!(Params, simpson_n)),
        ("max_depth", std::mem::offset_of!(Params, max_depth)),
        ("skip_empty", std::mem::offset_of!(Params, skip_empty)),
        ("debug_ray", std::mem::offset_of!(Params, debug_ray)),
        ("max_records", std::mem::offset_of!(Params, max_records)),
        ("quad_tol", std::mem::offset_of!(Params, quad_tol)),
        ("ert", std::mem::offset_of!(Params, ert)),
        ("step", std::mem::offset_of!(Params, step)),
        ("pass_budget", std::mem::offset_of!(Params, pass_budget)),
        ("first_pass", std::mem::offset_of!(Params, first_pass)),
        ("_pad0", std::mem::offset_of!(Params, _pad)),
        ("_pad1", std::mem::offset_of!(Params, _pad) + 4),
        ("_pad2", std::mem::offset_of!(Params, _pad) + 8),
    ];
    let host: Vec<(String, u32)> = host.iter().map(|(n, o)| ((*n).to_string(), *o as u32)).collect();
    assert_eq!(members, host);

    let (members, span) = wgsl_layout(&m, "RayState");
    assert_eq!(span as usize, std::mem::size_of::<RayState>());
    let host = [
        ("s0", std::mem::offset_of!(RayState, s0)),
        ("s1", std::mem::offset_of!(RayState, s1)),
        ("cell", std::mem::offset_of!(RayState, cell)),
    ];
    let host: Vec<(String, u32)> = host.iter().map(|(n, o)| ((*n).to_string(), *o as u32)).collect();
    assert_eq!(members, host);

    let (members, span) = wgsl_layout(&m, "Interval");
    assert_eq!(span as usize, std::mem::size_of::<GpuInterval>());
    let host = [
        ("a", std::mem::offset_of!(GpuInterval, a)),
        ("c0", std::mem::offset_of!(GpuInterval, c0)),
        ("cs", std::mem::offset_of!(GpuInterval, cs)),
    ];
    let host: Vec<(String, u32)> = host.iter().map(|(n, o)| ((*n).to_string(), *o as u32)).collect();
    assert_eq!(members, host);
}

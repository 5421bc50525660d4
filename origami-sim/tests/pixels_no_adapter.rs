//! Without a graphics adapter the pixel env fails with the renderer's clear error (its own test
//! binary: it changes the process's WGPU_BACKEND).

use origami_sim::pixels::{PixelConfig, PixelEnv};
use origami_sim::render::is_no_adapter;
use origami_sim::{EnvConfig, Task};

#[test]
fn no_adapter_is_a_clear_error() {
    // Linux has no DirectX 12: no adapter can be found for it.
    // SAFETY: the only test of this binary; no other thread reads the environment.
    unsafe { std::env::set_var("WGPU_BACKEND", "dx12") };
    let e = PixelEnv::new(EnvConfig::new(Task::Ruler), PixelConfig::default()).unwrap_err();
    assert!(is_no_adapter(&e), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains("no graphics adapter") && msg.contains("mesa-vulkan-drivers"),
        "{msg}"
    );
}

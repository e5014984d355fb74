//! A GPU command on a headless machine (no `XDG_RUNTIME_DIR`) prints no libwayland error:
//! Mesa's device-select layer asks the Wayland compositor for its default GPU at every
//! adapter enumeration, and libwayland then writes "error: XDG_RUNTIME_DIR is invalid or
//! not set in the environment." twice; `gpudem` runs itself again with
//! `NODEVICE_SELECT=1` to keep the layer quiet (see `quiet_device_select` in main.rs).
//! Where no Mesa Vulkan driver is installed the layer is absent and this passes without
//! testing anything; CI installs mesa-vulkan-drivers, so there it guards the fix.

use std::process::Command;

#[test]
fn adapters_on_a_headless_machine_print_no_wayland_error() {
    let out = Command::new(env!("CARGO_BIN_EXE_gpudem"))
        .arg("adapters")
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("NODEVICE_SELECT")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .expect("gpudem runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "adapters failed: {stderr}");
    assert!(
        !stderr.contains("XDG_RUNTIME_DIR"),
        "a headless adapter listing printed the libwayland error:\n{stderr}"
    );
    // The exec keeps the exit code: a refused argument still exits 2.
    let bad = Command::new(env!("CARGO_BIN_EXE_gpudem"))
        .args(["adapters", "--no-such-flag"])
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("NODEVICE_SELECT")
        .output()
        .expect("gpudem runs");
    assert_eq!(bad.status.code(), Some(2));
}

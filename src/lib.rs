//! # gpudem
//!
//! A discrete element method (DEM) engine for granular materials whose physics runs in WGSL
//! compute shaders through wgpu (any Vulkan, Metal or DX12 device, or Mesa's software
//! Vulkan driver), with a CPU reference integrator that checks every shader.
//!
//! Data flows one way, and the modules follow it:
//! `config` (TOML) -> scene -> state -> step pipeline (`gpu` stages and their `cpu`
//! mirrors) -> measurements -> `doe` -> calibrate / diagnose -> CLI (`commands`).

pub mod backend;
pub mod bench;
pub mod calibrate;
pub mod commands;
pub mod config;
pub mod cpu;
pub mod diagnose;
pub mod doe;
pub mod engine;
pub mod gpu;
pub mod measure;
pub mod parity;
pub mod physics;
pub mod run;
pub mod scene;
pub mod util;
pub mod validate;

//! Simulated scenes of origami-rs and their headless RGB-D renderer.

pub mod render;

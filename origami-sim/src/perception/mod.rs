//! The simulated camera and point tracker, the demonstration recorder, and the camera-based
//! observation modes (`origami`, `keypoints`); see `origami-sim/PERCEPTION.md`.
//!
//! - [`camera`]: a pinhole depth camera by Rapier ray casts ([`SimCamera`]).
//! - [`tracker`]: keypoints on a grid over the object's mask, tracked and lifted per frame
//!   ([`Tracker`]), the stand-in for SAM + CoTracker3 + depth lifting.
//! - [`observe`]: the `origami` and `keypoints` observation sources and their model cache.
//! - [`recorder`]: demonstrations of §IV-A-d with their test set and ground truth ([`record`]).

pub mod camera;
pub mod observe;
pub mod recorder;
pub mod tracker;

pub use camera::{CameraHit, SimCamera};
pub use observe::{CameraObs, CameraSource, PerceptionModel, cache_dir, make_env, model_for};
pub use recorder::{
    PARKED_ARM_Q, RawRecording, RecordConfig, Recording, goal_view, record,
    remove_stale_depth_frames, stage_raw,
};
pub use tracker::{
    Keypoint, SampleConfig, TrackRecorder, Tracker, TrackerConfig, sample_keypoints,
};

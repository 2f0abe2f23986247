//! Data preparation, beside the pipeline: from the real datasets to the files
//! the later stages read. May use `math`, `models` and `io`. [`avd`] turns an Active Vision Dataset scene into a prepared scene
//! file (`*.scene.json`, [`crate::io::scene_file`]); [`mat`] reads the MAT v5
//! files AVD ships; [`bigbird`] gives the viewpoint of every BigBIRD image
//! from the dataset's calibration (HDF5; feature `bigbird`); [`classifier`]
//! runs an ONNX classifier with MC-dropout on crops.

pub mod avd;
#[cfg(feature = "bigbird")]
pub mod bigbird;
pub mod classifier;
pub mod mat;

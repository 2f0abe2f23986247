//! Data preparation: from the real datasets to the files the later stages
//! read. [`avd`] turns an Active Vision Dataset scene into a prepared scene
//! file (`*.scene.json`, [`crate::scene_file`]); [`mat`] reads the MAT v5
//! files AVD ships; [`bigbird`] gives the viewpoint of every BigBIRD image
//! from the dataset's calibration (HDF5; feature `bigbird`).

pub mod avd;
#[cfg(feature = "bigbird")]
pub mod bigbird;
pub mod mat;

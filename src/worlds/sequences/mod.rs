//! Image sequences of single objects for the sequential classifier (thesis
//! Ch. 5): each object seen in a sequence of images, each image giving an
//! MC-dropout cloud {γ_t} and the single γ_t of a pass without dropout
//! ([`ImageEvidence`]). Simulated ([`sim`], the scenario of Sec. 5.3.A) or
//! replayed from real classifier summaries ([`avd`], Home_005's
//! detections in capture order).

pub mod avd;
pub mod sim;

use crate::beliefs::sequential::ImageEvidence;

/// One object's images, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectSequence {
    /// The object's id (AVD: its instance id).
    pub id: u32,
    /// Index into the classes of its [`SequenceSet`].
    pub true_class: usize,
    /// A name for each image (AVD: the image file).
    pub image_names: Vec<String>,
    pub images: Vec<ImageEvidence>,
}

/// The sequences of one run: the candidate classes and every object.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceSet {
    pub classes: Vec<String>,
    pub objects: Vec<ObjectSequence>,
}

pub use crate::math::random::stream_seed;

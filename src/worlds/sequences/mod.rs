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

/// A seed for one stream of a run (object, purpose), from the run's seed:
/// splitmix64 of their combination, so streams do not overlap and the
/// same inputs give the same stream in every process.
pub fn stream_seed(seed: u64, parts: &[u64]) -> u64 {
    let mut x = seed;
    for &p in parts {
        x = splitmix64(x ^ splitmix64(p.wrapping_add(0x9e37_79b9_7f4a_7c15)));
    }
    splitmix64(x)
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

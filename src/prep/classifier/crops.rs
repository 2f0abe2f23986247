//! Crops and torchvision-style preprocessing of images.

use super::config::{Preprocess, Resize};
use image::RgbImage;

/// The crop of a detection: its box grown by `margin` of its size on each
/// side, clamped to the image. `None` for a box outside the image.
pub fn crop(image: &RgbImage, bbox: [u32; 4], margin: f64) -> Option<RgbImage> {
    let [x0, y0, x1, y1] = bbox;
    let (w, h) = (image.width(), image.height());
    if x1 <= x0 || y1 <= y0 || x0 >= w || y0 >= h {
        return None;
    }
    let mx = (f64::from(x1 - x0) * margin).round() as u32;
    let my = (f64::from(y1 - y0) * margin).round() as u32;
    let (left, top) = (x0.saturating_sub(mx), y0.saturating_sub(my));
    let (right, bottom) = (
        x1.min(w).saturating_add(mx).min(w),
        y1.min(h).saturating_add(my).min(h),
    );
    Some(image::imageops::crop_imm(image, left, top, right - left, bottom - top).to_image())
}

/// Weights of a triangle-filter (bilinear, antialiased when shrinking: the
/// filter widens by the shrink factor, as PIL's and the `image` crate's
/// Triangle do) resize of `n_in` samples to `n_out`, for the outputs
/// `first..first + count`: per output, its first tap and normalised weights.
fn triangle_weights(n_in: u32, n_out: u32, first: u32, count: u32) -> Vec<(usize, Vec<f32>)> {
    let ratio = n_in as f32 / n_out as f32;
    let widen = ratio.max(1.0);
    (first..first + count)
        .map(|o| {
            let centre = (o as f32 + 0.5) * ratio;
            let left = ((centre - widen).floor().max(0.0) as u32).min(n_in - 1);
            let right = ((centre + widen).ceil() as u32).clamp(left + 1, n_in);
            let mut w: Vec<f32> = (left..right)
                .map(|i| (1.0 - ((i as f32 - (centre - 0.5)) / widen).abs()).max(0.0))
                .collect();
            let sum: f32 = w.iter().sum();
            if sum > 0.0 {
                w.iter_mut().for_each(|v| *v /= sum);
            }
            (left as usize, w)
        })
        .collect()
}

/// The network input of a crop: resized with a triangle filter, then
/// (scale·v − mean) / std per channel, channel-major [3, height, width].
/// Separable, straight into the f32 planes (the `image` crate's generic
/// resize took 0.9 ms per crop, 6× the classification itself).
pub fn preprocess(p: &Preprocess, crop: &RgbImage) -> Vec<f32> {
    let (w, h) = (crop.width().max(1), crop.height().max(1));
    // The resized size and the window of it that becomes the input.
    let (rw, rh) = match p.resize {
        Resize::Stretch => (p.width, p.height),
        // As torchvision's Resize(int): the shorter side becomes `target`,
        // the longer one int(target · long / short).
        Resize::ShorterSide => {
            let target = p.resize_shorter_to.unwrap_or(p.width.max(p.height));
            let long = |a: u32, b: u32| (u64::from(target) * u64::from(a) / u64::from(b)) as u32;
            let (rw, rh) = if w <= h {
                (target, long(h, w))
            } else {
                (long(w, h), target)
            };
            (rw.max(p.width), rh.max(p.height))
        }
    };
    // CenterCrop's offsets: int(round((size − crop) / 2)), Python's round
    // halving to even.
    let offset = |size: u32, crop: u32| (f64::from(size - crop) / 2.0).round_ties_even() as u32;
    let (plane, width) = ((p.width * p.height) as usize, p.width as usize);
    let mut out = vec![0.0f32; 3 * plane];
    if crop.width() == 0 || crop.height() == 0 {
        return out;
    }
    let xs = triangle_weights(w, rw, offset(rw, p.width), p.width);
    let ys = triangle_weights(h, rh, offset(rh, p.height), p.height);
    // Horizontal pass over every source row: [h][width][3].
    let src = crop.as_raw();
    let mut rows = vec![0.0f32; h as usize * width * 3];
    for y in 0..h as usize {
        let line = &src[y * w as usize * 3..(y + 1) * w as usize * 3];
        for (x, (left, weights)) in xs.iter().enumerate() {
            let mut acc = [0.0f32; 3];
            for (k, wt) in weights.iter().enumerate() {
                let px = &line[(left + k) * 3..(left + k) * 3 + 3];
                for c in 0..3 {
                    acc[c] += wt * f32::from(px[c]);
                }
            }
            rows[(y * width + x) * 3..(y * width + x) * 3 + 3].copy_from_slice(&acc);
        }
    }
    // Vertical pass and normalisation.
    let factor: [f32; 3] = std::array::from_fn(|c| p.scale / p.std[c]);
    let offset: [f32; 3] = std::array::from_fn(|c| p.mean[c] / p.std[c]);
    for (y, (top, weights)) in ys.iter().enumerate() {
        for x in 0..width {
            let mut acc = [0.0f32; 3];
            for (k, wt) in weights.iter().enumerate() {
                let i = ((top + k) * width + x) * 3;
                for c in 0..3 {
                    acc[c] += wt * rows[i + c];
                }
            }
            for c in 0..3 {
                out[c * plane + y * width + x] = acc[c] * factor[c] - offset[c];
            }
        }
    }
    out
}

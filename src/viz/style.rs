//! The one palette of every figure and recording (docs/design.md#figures):
//! a method's colour is fixed by its name for the whole study, data layers
//! (capture points, objects, fronts, ground truth) are neutral greys that no
//! method uses, and curves of one method's objects take a sequential scale.

use std::fmt;

/// An sRGB colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    /// `#rrggbb`, as SVG writes it.
    pub fn hex(self) -> String {
        format!("#{:02x}{:02x}{:02x}", self.0, self.1, self.2)
    }

    /// The `[r, g, b]` of a recording's colours.
    pub fn rgb(self) -> [u8; 3] {
        [self.0, self.1, self.2]
    }
}

impl fmt::Display for Rgb {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.hex())
    }
}

/// Method colours, in the order a study lists its methods: Okabe and Ito's
/// colour-blind-safe set without its black and its yellow (too light on
/// white), then two darker tones. No grey: greys are data layers.
pub const METHOD_COLOURS: [Rgb; 8] = [
    Rgb(0, 114, 178),   // blue
    Rgb(213, 94, 0),    // vermillion
    Rgb(0, 158, 115),   // bluish green
    Rgb(204, 121, 167), // reddish purple
    Rgb(230, 159, 0),   // orange
    Rgb(86, 180, 233),  // sky blue
    Rgb(140, 86, 75),   // brown
    Rgb(117, 62, 160),  // violet
];

/// What a figure shows that is not a method's estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layer {
    /// The places a replayed scene was captured from.
    CapturePoints,
    /// The true objects (and true paths: ground truth).
    Truth,
    /// Objects no method observed.
    Unseen,
    /// Each object's front direction ψ = 0.
    Front,
}

impl Layer {
    /// The layer's grey.
    pub fn colour(self) -> Rgb {
        match self {
            Layer::Truth => Rgb(40, 40, 40),
            Layer::Unseen => Rgb(120, 120, 120),
            Layer::Front => Rgb(150, 150, 150),
            Layer::CapturePoints => Rgb(190, 190, 190),
        }
    }
}

/// The colours of a study's methods: the `i`-th listed method takes
/// [`METHOD_COLOURS`]`[i]` (cycling past eight) in every figure and in the
/// recording.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Palette {
    methods: Vec<String>,
}

impl Palette {
    /// The palette of a study listing `methods` in this order.
    pub fn new<S: AsRef<str>>(methods: &[S]) -> Self {
        let mut listed: Vec<String> = Vec::new();
        for m in methods {
            if !listed.iter().any(|l| l == m.as_ref()) {
                listed.push(m.as_ref().to_string());
            }
        }
        Palette { methods: listed }
    }

    /// The colour of `method`; a method the study does not list takes the
    /// colour after the listed ones (it is added, so it keeps it).
    pub fn colour(&mut self, method: &str) -> Rgb {
        let i = match self.methods.iter().position(|m| m == method) {
            Some(i) => i,
            None => {
                self.methods.push(method.to_string());
                self.methods.len() - 1
            }
        };
        METHOD_COLOURS[i % METHOD_COLOURS.len()]
    }

    /// The colour of a listed method, without adding one.
    pub fn listed(&self, method: &str) -> Option<Rgb> {
        self.methods
            .iter()
            .position(|m| m == method)
            .map(|i| METHOD_COLOURS[i % METHOD_COLOURS.len()])
    }

    /// The methods, in their colours' order.
    pub fn methods(&self) -> &[String] {
        &self.methods
    }
}

/// Stops of the viridis scale (perceptually uniform, dark to light).
const VIRIDIS: [Rgb; 6] = [
    Rgb(68, 1, 84),
    Rgb(65, 68, 135),
    Rgb(42, 120, 142),
    Rgb(34, 168, 132),
    Rgb(122, 209, 81),
    Rgb(253, 231, 37),
];

/// The colour of item `i` of `n` ordered items (one method's objects, or
/// α values) on the viridis scale, stopping short of its palest yellow.
pub fn sequential(i: usize, n: usize) -> Rgb {
    let t = if n <= 1 {
        0.0
    } else {
        0.9 * i as f64 / (n - 1) as f64
    };
    let x = t * (VIRIDIS.len() - 1) as f64;
    let k = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - k as f64;
    let (a, b) = (VIRIDIS[k], VIRIDIS[k + 1]);
    let mix = |p: u8, q: u8| (f64::from(p) + f * (f64::from(q) - f64::from(p))).round() as u8;
    Rgb(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Which image files a figure is written as.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FigureFormats {
    Png,
    Svg,
    /// PNG for screens, SVG beside it for papers.
    #[default]
    PngAndSvg,
}

impl FigureFormats {
    pub fn png(self) -> bool {
        self != FigureFormats::Svg
    }

    pub fn svg(self) -> bool {
        self != FigureFormats::Png
    }
}

impl std::str::FromStr for FigureFormats {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "png" => Ok(Self::Png),
            "svg" => Ok(Self::Svg),
            "png,svg" | "svg,png" | "both" => Ok(Self::PngAndSvg),
            _ => Err(format!(
                "`{s}` is not a figure format: expected png, svg or png,svg"
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn methods_keep_their_listed_colour_and_never_take_a_grey() {
        let mut p = Palette::new(&["JLP-BSP R1", "WEU R2", "JLP-BSP R1"]);
        assert_eq!(p.methods().len(), 2);
        assert_eq!(p.colour("WEU R2"), METHOD_COLOURS[1]);
        assert_eq!(p.colour("JLP-BSP R1"), METHOD_COLOURS[0]);
        assert_eq!(p.colour("new"), METHOD_COLOURS[2]);
        assert_eq!(p.listed("new"), Some(METHOD_COLOURS[2]));
        let layers = [
            Layer::CapturePoints,
            Layer::Truth,
            Layer::Unseen,
            Layer::Front,
        ];
        for c in METHOD_COLOURS {
            // A grey has r = g = b; every method colour is far from that.
            let spread = c.0.max(c.1).max(c.2) - c.0.min(c.1).min(c.2);
            assert!(spread > 60, "{c} is too grey");
            assert!(layers.iter().all(|l| l.colour() != c));
        }
        let distinct: std::collections::HashSet<Rgb> = METHOD_COLOURS.into_iter().collect();
        assert_eq!(distinct.len(), METHOD_COLOURS.len());
    }

    #[test]
    fn sequential_runs_from_the_dark_end_and_parses_formats() {
        assert_eq!(sequential(0, 5), VIRIDIS[0]);
        assert_eq!(sequential(0, 1), VIRIDIS[0]);
        let last = sequential(4, 5);
        assert!(last.1 > 150, "{last}");
        assert_eq!("png".parse(), Ok(FigureFormats::Png));
        assert_eq!("png,svg".parse(), Ok(FigureFormats::PngAndSvg));
        assert!("pdf".parse::<FigureFormats>().is_err());
        assert_eq!(Rgb(0, 114, 178).hex(), "#0072b2");
    }
}

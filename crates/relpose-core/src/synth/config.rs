//! The settings of a [`SceneSampler`](super::SceneSampler) ([`SynthConfig`]) and the scene
//! families and rigs they choose from.

use std::path::PathBuf;

use super::SynthError;
use crate::camera::ImageSize;

/// Which family of scenes to draw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Family {
    /// Object group on a table, cameras around it.
    Object,
    /// Room or street, cameras moving freely around a common point.
    Free,
    /// Room or street, the second camera ahead of or behind the first along its heading
    /// (driving, walking).
    Forward,
    /// Room or street, cameras turned on the spot with a tiny baseline (hand-held).
    Handheld,
    /// Object and free scenes, half and half.
    #[default]
    Mixed,
}

impl std::str::FromStr for Family {
    type Err = SynthError;
    fn from_str(s: &str) -> Result<Self, SynthError> {
        match s {
            "object" => Ok(Self::Object),
            "free" => Ok(Self::Free),
            "forward" => Ok(Self::Forward),
            "handheld" => Ok(Self::Handheld),
            "mixed" => Ok(Self::Mixed),
            _ => Err(SynthError::UnknownName {
                what: "family",
                name: s.into(),
                expected: "object, free, forward, handheld, mixed",
            }),
        }
    }
}

/// Which rig object-centric scenes use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RigChoice {
    /// The real DTU rig, positions 1-49.
    Dtu49,
    /// The real DTU rig, positions 1-64.
    Dtu64,
    /// A Middlebury-like ring (narrow lens, rolls of 0/90/180 degrees).
    Ring,
    /// Random cameras on a sphere cap (random lens and image size).
    Cap,
    /// A mix: cap 45 %, DTU-49 20 %, DTU-64 10 %, ring 25 %.
    #[default]
    Random,
}

impl std::str::FromStr for RigChoice {
    type Err = SynthError;
    fn from_str(s: &str) -> Result<Self, SynthError> {
        match s {
            "dtu49" => Ok(Self::Dtu49),
            "dtu64" => Ok(Self::Dtu64),
            "ring" => Ok(Self::Ring),
            "cap" => Ok(Self::Cap),
            "random" => Ok(Self::Random),
            _ => Err(SynthError::UnknownName {
                what: "rig",
                name: s.into(),
                expected: "dtu49, dtu64, ring, cap, random",
            }),
        }
    }
}

/// The rig a sample was actually drawn with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RigKind {
    /// DTU positions 1-49.
    Dtu49,
    /// DTU positions 1-64.
    Dtu64,
    /// Middlebury-like ring.
    Ring,
    /// Random sphere cap.
    Cap,
    /// Free motion.
    Free,
    /// Forward or backward motion.
    Forward,
    /// Hand-held rotation on the spot.
    Handheld,
}

impl RigKind {
    /// The rig's name (`dtu49`, `dtu64`, `ring`, `cap`, `free`).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Dtu49 => "dtu49",
            Self::Dtu64 => "dtu64",
            Self::Ring => "ring",
            Self::Cap => "cap",
            Self::Free => "free",
            Self::Forward => "forward",
            Self::Handheld => "handheld",
        }
    }

    /// The family: `object` for the object-centric rigs, else the rig's own name (`free`,
    /// `forward`, `handheld`).
    pub fn family(self) -> &'static str {
        match self {
            Self::Free | Self::Forward | Self::Handheld => self.as_str(),
            _ => "object",
        }
    }
}

impl std::str::FromStr for RigKind {
    type Err = SynthError;
    fn from_str(s: &str) -> Result<Self, SynthError> {
        match s {
            "dtu49" => Ok(Self::Dtu49),
            "dtu64" => Ok(Self::Dtu64),
            "ring" => Ok(Self::Ring),
            "cap" => Ok(Self::Cap),
            "free" => Ok(Self::Free),
            "forward" => Ok(Self::Forward),
            "handheld" => Ok(Self::Handheld),
            _ => Err(SynthError::UnknownName {
                what: "rig",
                name: s.into(),
                expected: "dtu49, dtu64, ring, cap, free, forward, handheld",
            }),
        }
    }
}

/// Settings of a [`SceneSampler`]; `Default` is seeded (seed 0) and renders 227x227.
///
/// [`SceneSampler`]: super::SceneSampler
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    /// Seed of every random choice.
    pub seed: u64,
    /// Output image size.
    pub size: ImageSize,
    /// Scene family.
    pub family: Family,
    /// Rig of the object-centric family.
    pub rig: RigChoice,
    /// Share of textureless scenes, in [0, 1].
    pub textureless_share: f64,
    /// Share of textured surfaces that show a photograph (when `textures_dir` has any).
    pub photo_share: f64,
    /// Rays per pixel per axis (>= 1; 2 means 2x2).
    pub supersample: u32,
    /// Whether to add sensor noise (sigma drawn per sample, 0-4 levels).
    pub noise: bool,
    /// Whether each view gets a camera's and a file format's effects ([`photo`]: vignetting,
    /// blur, JPEG compression), drawn from a random stream of its own (off: the samples of
    /// earlier versions, unchanged).
    ///
    /// [`photo`]: super::photo
    pub photo_effects: bool,
    /// Whether surfaces get specular highlights ([`world::Gloss`]: 60 % of them, of random
    /// strength and sharpness), drawn from a random stream of their own (off: matte
    /// surfaces, the samples of earlier versions, unchanged).
    ///
    /// [`world::Gloss`]: super::world::Gloss
    pub specular: bool,
    /// A folder of photographs to use as textures.
    pub textures_dir: Option<PathBuf>,
    /// How many procedural textures to make.
    pub procedural_textures: usize,
    /// Seed of the texture bank (the bank is shared by samplers of any `seed`).
    pub bank_seed: u64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            size: ImageSize::new(227, 227),
            family: Family::Mixed,
            rig: RigChoice::Random,
            textureless_share: 0.3,
            photo_share: 0.5,
            supersample: 2,
            noise: true,
            photo_effects: false,
            specular: false,
            textures_dir: None,
            procedural_textures: 60,
            bank_seed: 0x5EED,
        }
    }
}

impl SynthConfig {
    /// Sets the seed.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    /// Sets the output image size.
    pub fn with_size(mut self, size: ImageSize) -> Self {
        self.size = size;
        self
    }
    /// Sets the scene family.
    pub fn with_family(mut self, family: Family) -> Self {
        self.family = family;
        self
    }
    /// Sets the rig of the object-centric family.
    pub fn with_rig(mut self, rig: RigChoice) -> Self {
        self.rig = rig;
        self
    }
    /// Sets the share of textureless scenes.
    pub fn with_textureless_share(mut self, share: f64) -> Self {
        self.textureless_share = share;
        self
    }
    /// Sets the share of photographs among textures.
    pub fn with_photo_share(mut self, share: f64) -> Self {
        self.photo_share = share;
        self
    }
    /// Sets the supersampling factor per axis.
    pub fn with_supersample(mut self, supersample: u32) -> Self {
        self.supersample = supersample;
        self
    }
    /// Turns the photographic effects ([`photo`]) on or off.
    ///
    /// [`photo`]: super::photo
    pub fn with_photo_effects(mut self, on: bool) -> Self {
        self.photo_effects = on;
        self
    }
    /// Turns specular highlights ([`world::Gloss`]) on or off.
    ///
    /// [`world::Gloss`]: super::world::Gloss
    pub fn with_specular(mut self, on: bool) -> Self {
        self.specular = on;
        self
    }
    /// Turns sensor noise on or off.
    pub fn with_noise(mut self, noise: bool) -> Self {
        self.noise = noise;
        self
    }
    /// Uses the photographs of a folder as textures.
    pub fn with_textures_dir(mut self, dir: Option<PathBuf>) -> Self {
        self.textures_dir = dir;
        self
    }
    /// Sets the number of procedural textures.
    pub fn with_procedural_textures(mut self, count: usize) -> Self {
        self.procedural_textures = count;
        self
    }

    /// Checks every value. The image size must be within the image limits of
    /// [`crate::preprocess`] (65,535 pixels a side, `RELPOSE_MAX_IMAGE_PIXELS` = 100
    /// megapixels by default in all).
    pub fn validate(&self) -> Result<(), SynthError> {
        if self.size.width == 0 || self.size.height == 0 {
            return Err(SynthError::Config {
                name: "size",
                value: self.size.to_string(),
                reason: "width and height must be positive",
            });
        }
        crate::preprocess::check_image_size(self.size, "synth image size")
            .map_err(SynthError::Size)?;
        if !(0.0..=1.0).contains(&self.textureless_share) {
            return Err(SynthError::Config {
                name: "textureless_share",
                value: self.textureless_share.to_string(),
                reason: "must be in [0, 1]",
            });
        }
        if !(0.0..=1.0).contains(&self.photo_share) {
            return Err(SynthError::Config {
                name: "photo_share",
                value: self.photo_share.to_string(),
                reason: "must be in [0, 1]",
            });
        }
        if !(1..=8).contains(&self.supersample) {
            return Err(SynthError::Config {
                name: "supersample",
                value: self.supersample.to_string(),
                reason: "must be 1-8",
            });
        }
        if self.procedural_textures == 0 && self.textures_dir.is_none() {
            return Err(SynthError::Config {
                name: "procedural_textures",
                value: "0".into(),
                reason: "needs at least one texture when no textures_dir is given",
            });
        }
        Ok(())
    }
}

//! [`RobustLoss`], the robust loss of a squared residual, by name and scale.

/// The robust loss `rho(s)` of a squared residual `s` (pixels squared).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RobustLoss {
    /// `s` (least squares).
    Trivial,
    /// Quadratic below `scale`, linear above: `s` or `2 c sqrt(s) - c^2`.
    Huber {
        /// The residual (pixels) where the loss turns linear.
        scale: f64,
    },
    /// `c^2 log(1 + s / c^2)`.
    Cauchy {
        /// The residual (pixels) of half weight.
        scale: f64,
    },
    /// `min(s, c^2)`: residuals above `scale` do not count.
    Truncated {
        /// The cut-off residual (pixels).
        scale: f64,
    },
}

impl RobustLoss {
    /// The loss named `name` (`trivial` or `none`, `huber`, `cauchy`, `truncated`) with the
    /// residual `scale` in pixels, which must be finite and positive (it is ignored by
    /// `trivial`). The error says what is wrong.
    pub fn from_name(name: &str, scale: f64) -> Result<Self, String> {
        let needs_scale = !matches!(name, "trivial" | "none");
        if needs_scale && !(scale.is_finite() && scale > 0.0) {
            return Err(format!(
                "loss_scale must be a finite number of pixels above 0, got {scale}"
            ));
        }
        Ok(match name {
            "trivial" | "none" => Self::Trivial,
            "huber" => Self::Huber { scale },
            "cauchy" => Self::Cauchy { scale },
            "truncated" => Self::Truncated { scale },
            other => {
                return Err(format!(
                    "unknown loss {other:?}; known: trivial, huber, cauchy, truncated"
                ));
            }
        })
    }

    /// The loss of a squared residual.
    #[inline]
    pub fn rho(&self, s: f64) -> f64 {
        match *self {
            Self::Trivial => s,
            Self::Huber { scale } => {
                let c2 = scale * scale;
                if s <= c2 { s } else { 2.0 * scale * s.sqrt() - c2 }
            }
            Self::Cauchy { scale } => {
                let c2 = scale * scale;
                c2 * (s / c2).ln_1p()
            }
            Self::Truncated { scale } => s.min(scale * scale),
        }
    }

    /// The IRLS weight `rho'(s)`.
    #[inline]
    pub fn weight(&self, s: f64) -> f64 {
        match *self {
            Self::Trivial => 1.0,
            Self::Huber { scale } => {
                if s <= scale * scale {
                    1.0
                } else {
                    scale / s.sqrt()
                }
            }
            Self::Cauchy { scale } => 1.0 / (1.0 + s / (scale * scale)),
            Self::Truncated { scale } => {
                if s <= scale * scale {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }

    /// The same loss with its scale multiplied by `k` (unit conversions).
    pub fn scaled(&self, k: f64) -> Self {
        match *self {
            Self::Trivial => Self::Trivial,
            Self::Huber { scale } => Self::Huber { scale: scale * k },
            Self::Cauchy { scale } => Self::Cauchy { scale: scale * k },
            Self::Truncated { scale } => Self::Truncated { scale: scale * k },
        }
    }

    pub(super) fn check(&self) -> bool {
        match *self {
            Self::Trivial => true,
            Self::Huber { scale } | Self::Cauchy { scale } | Self::Truncated { scale } => {
                scale > 0.0 && scale.is_finite()
            }
        }
    }
}

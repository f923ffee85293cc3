//! Written by benches/confidence_calibration.py --fit (do not edit): the logistic weights of
//! [`super::confidence`], intercept first, fitted on the records of these scenes (1422 records,
//! 2026-12-22): beer_handheld, castle, dino_hemisphere, dino_ring, dtu_scan24, fountain,
//! synth_cap_flat, synth_forward, synth_free, synth_handheld.

/// A pose from matches with the CNN's at hand (two-stage): MATCH_FEATURES.
pub const WITH_CNN: [f64; 11] = [
    -5.37279,
    1.18509,
    2.27418,
    -2.60224,
    -0.500081,
    -0.847405,
    0.0,
    -0.638954,
    0.333691,
    -0.00835025,
    -0.844591,
];
/// A pose from matches without a CNN (features): MATCH_FEATURES, `cnn_far` unused.
pub const WITHOUT_CNN: [f64; 11] = [
    -6.6564, 1.34101, 2.57801, -2.96173, -0.481648, -0.73576, 0.0, 0.0, 0.226888, -0.0896654,
    -0.969958,
];
/// The CNN's pose: whether K was unknown.
pub const CNN: [f64; 2] = [-3.66427, 0.294535];

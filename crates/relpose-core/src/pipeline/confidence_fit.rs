//! Written by benches/confidence_calibration.py --fit (do not edit): the logistic weights of
//! [`super::confidence`], intercept first, fitted on the records of these scenes (2702 records,
//! 2026-12-25): beer_handheld, castle, dino_hemisphere, dino_ring, dtu_scan24, fountain,
//! synth_cap_flat, synth_cap_flat_b, synth_cap_flat_c, synth_forward, synth_forward_b,
//! synth_forward_c, synth_free, synth_free_b, synth_free_c, synth_handheld, synth_handheld_b,
//! synth_handheld_c.

/// A pose from matches with the CNN's at hand (two-stage): MATCH_FEATURES.
pub const WITH_CNN: [f64; 11] = [
    -6.08763, 1.55001, 1.1596, -3.68456, -0.304421, -1.52206, 0.0, -0.860091, 0.157726, 0.324404,
    -0.978942,
];
/// A pose from matches without a CNN (features): MATCH_FEATURES, `cnn_far` unused.
pub const WITHOUT_CNN: [f64; 11] = [
    -7.93834, 1.7967, 0.494058, -3.61246, -0.206937, -1.41113, 0.0, 0.0, 0.0410779, 0.257923,
    -1.00219,
];
/// The CNN's pose: whether K was unknown.
pub const CNN: [f64; 2] = [-3.4095, 0.0];
/// A pose of `--method cnn`: the intercept alone.
pub const CNN_METHOD: [f64; 1] = [-3.85015];

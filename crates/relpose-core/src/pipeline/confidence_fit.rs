//! Written by benches/confidence_calibration.py --fit (do not edit): the logistic weights of
//! [`super::confidence`], intercept first, fitted on the records of these scenes (2702 records,
//! 2026-12-25): beer_handheld, castle, dino_hemisphere, dino_ring, dtu_scan24, fountain,
//! synth_cap_flat, synth_cap_flat_b, synth_cap_flat_c, synth_forward, synth_forward_b,
//! synth_forward_c, synth_free, synth_free_b, synth_free_c, synth_handheld, synth_handheld_b,
//! synth_handheld_c.

/// A pose from matches with the CNN's at hand (two-stage): MATCH_FEATURES.
pub const WITH_CNN: [f64; 11] = [
    -6.87753, 1.27579, 1.88814, -0.913317, -0.709196, -0.836863, 0.0, -0.806177, 0.324274,
    0.141859, -0.92018,
];
/// A pose from matches without a CNN (features): MATCH_FEATURES, `cnn_far` unused.
pub const WITHOUT_CNN: [f64; 11] = [
    -8.81944, 1.56303, 1.26242, -0.750503, -0.624401, -0.752625, 0.0, 0.0, 0.220719, 0.0538702,
    -0.929437,
];
/// The CNN's pose: whether K was unknown.
pub const CNN: [f64; 2] = [-4.71345, 1.22762];
/// A pose of `--method cnn`: the intercept alone.
pub const CNN_METHOD: [f64; 1] = [-3.85015];

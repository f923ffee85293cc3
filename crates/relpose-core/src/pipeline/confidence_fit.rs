//! Written by benches/confidence_calibration.py --fit (do not edit): the logistic weights of
//! [`super::confidence`], intercept first, fitted on the records of these scenes (2702 records,
//! 2026-12-25): beer_handheld, castle, dino_hemisphere, dino_ring, dtu_scan24, fountain,
//! synth_cap_flat, synth_cap_flat_b, synth_cap_flat_c, synth_forward, synth_forward_b,
//! synth_forward_c, synth_free, synth_free_b, synth_free_c, synth_handheld, synth_handheld_b,
//! synth_handheld_c.

/// A pose from matches with the CNN's at hand (two-stage): MATCH_FEATURES.
pub const WITH_CNN: [f64; 11] = [
    -5.9591, 1.05217, 2.5689, -1.2379, -0.66374, -0.876125, 0.0, -0.82019, 0.319736, 0.103437,
    -0.939819,
];
/// A pose from matches without a CNN (features): MATCH_FEATURES, `cnn_far` unused.
pub const WITHOUT_CNN: [f64; 11] = [
    -8.05634, 1.34758, 1.91431, -0.888599, -0.602831, -0.786704, 0.0, 0.0, 0.207831, 0.0275398,
    -0.974207,
];
/// The CNN's pose: whether K was unknown.
pub const CNN: [f64; 2] = [-4.08123, 1.07967];

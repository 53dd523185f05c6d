//! Helpers shared by the integration tests.

/// A small campaign of quick one-grain jobs (coarse mesh, 1.2 % shear):
/// the reference and `lobes` at A = 0.16, uniform angles `thetas`.
pub fn spec(name: &str, lobes: &[u32], thetas: &[f64]) -> String {
    serde_json::json!({
        "name": name,
        "description": "test campaign",
        "base": { "mesh": { "size_m": 1e-3 }, "protocol": { "gamma_max": 0.012 } },
        "sweep": {
            "amplitude": [0.16],
            "lobes": lobes,
            "sizes": [1],
            "orientation": [{ "protocol": "uniform", "theta_deg": thetas }]
        }
    })
    .to_string()
}

//! The observation: its layout (defined here once; the env docstring's table is generated from
//! [`OBS_EGO_FIELDS`] and [`OBS_VEHICLE_FIELDS`]) and the function that writes it.

use crate::world::Simulator;

/// Normalization scales of the observation: positions (m), velocities (m/s), the lateral offset (m).
pub const POS_SCALE: f64 = 150.0;
pub const VEL_SCALE: f64 = 30.0;
pub const LAT_SCALE: f64 = 4.0;
/// Observation elements of the ego, and of each of the k nearest other vehicles.
pub const EGO_OBS: usize = 4;
pub const PER_VEHICLE_OBS: usize = 5;
/// The largest `k_nearest`.
pub const MAX_K_NEAREST: usize = 16;

/// One element of the observation: a short name, what it is, and how it is scaled (every
/// element is clipped to [-1, 1] after scaling). The env docstring's table is generated from these.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObsField {
    pub name: &'static str,
    pub description: &'static str,
    pub scale: &'static str,
}

const fn obs(name: &'static str, description: &'static str, scale: &'static str) -> ObsField {
    ObsField {
        name,
        description,
        scale,
    }
}

/// The ego's elements, indices 0..EGO_OBS (the scales' numbers are the constants above; a test
/// keeps them equal).
pub const OBS_EGO_FIELDS: [ObsField; EGO_OBS] = [
    obs("v", "ego speed", "/ v_max (40)"),
    obs(
        "s",
        "ego path coordinate s (0 at the merge point; the merge zone ends at 120 m)",
        "/ 150 m",
    ),
    obs(
        "u_prev",
        "previous applied acceleration u",
        "/ max(|U_min|, U_max)",
    ),
    obs("d", "ego lateral offset d", "/ 4 m"),
];

/// The elements of the k-th nearest other vehicle, indices EGO_OBS + PER_VEHICLE_OBS·k + 0..5.
pub const OBS_VEHICLE_FIELDS: [ObsField; PER_VEHICLE_OBS] = [
    obs(
        "dx",
        "x of the k-th nearest other vehicle relative to the ego",
        "/ 150 m",
    ),
    obs("dy", "y of it relative to the ego", "/ 150 m"),
    obs("dvx", "its x velocity relative to the ego", "/ 30 m/s"),
    obs("dvy", "its y velocity relative to the ego", "/ 30 m/s"),
    obs(
        "present",
        "presence flag (1 if the slot holds a vehicle, else 0; the slot is then all 0)",
        "",
    ),
];

/// Writes the observation of `sim` into `obs` (the table of [`OBS_EGO_FIELDS`] and
/// [`OBS_VEHICLE_FIELDS`]; every element lies in [-1, 1]): the ego, then the `k_nearest`
/// nearest other vehicles (by centre distance, ties by index), absent slots all 0. `prev_u` is
/// the previous applied acceleration; `order` is scratch.
pub fn observe(
    sim: &Simulator,
    prev_u: f64,
    k_nearest: usize,
    order: &mut Vec<usize>,
    obs: &mut [f32],
) {
    let road = sim.road();
    let f = &sim.scenario().filter;
    let ego = sim.ego();
    let u_scale = f.u_min.abs().max(f.u_max.abs());
    let c = |x: f64| x.clamp(-1.0, 1.0) as f32;
    obs[0] = c(ego.v / f.v_max.max(1.0));
    obs[1] = c(ego.s / POS_SCALE);
    obs[2] = c(prev_u / u_scale);
    obs[3] = c(ego.d / LAT_SCALE);
    let pe = ego.position(road);
    let ve = ego.tangent(road) * ego.v;
    order.clear();
    order.extend(0..sim.others().len());
    let d = sim.distances();
    order.sort_unstable_by(|&i, &j| d[i].total_cmp(&d[j]).then(i.cmp(&j)));
    for slot in 0..k_nearest {
        let o = &mut obs[EGO_OBS + PER_VEHICLE_OBS * slot..EGO_OBS + PER_VEHICLE_OBS * (slot + 1)];
        match order.get(slot) {
            Some(&i) => {
                let m = &sim.others()[i];
                let dp = m.position(road) - pe;
                let dv = m.tangent(road) * m.v - ve;
                o.copy_from_slice(&[
                    c(dp.x / POS_SCALE),
                    c(dp.y / POS_SCALE),
                    c(dv.x / VEL_SCALE),
                    c(dv.y / VEL_SCALE),
                    1.0,
                ]);
            }
            None => o.fill(0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn observation_scales_are_the_constants() {
        assert_eq!(OBS_EGO_FIELDS[1].scale, format!("/ {POS_SCALE} m"));
        assert_eq!(OBS_EGO_FIELDS[3].scale, format!("/ {LAT_SCALE} m"));
        assert_eq!(
            OBS_EGO_FIELDS[0].scale,
            format!("/ v_max ({})", crate::FilterConfig::default().v_max)
        );
        for f in &OBS_VEHICLE_FIELDS[..2] {
            assert_eq!(f.scale, format!("/ {POS_SCALE} m"));
        }
        for f in &OBS_VEHICLE_FIELDS[2..4] {
            assert_eq!(f.scale, format!("/ {VEL_SCALE} m/s"));
        }
        let merge_end = crate::world::scenario::RoadConfig::default().merge_end;
        assert!(OBS_EGO_FIELDS[1]
            .description
            .contains(&format!("ends at {merge_end} m")));
    }
}

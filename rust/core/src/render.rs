//! Top-down rendering of the simulator into an RGB image (tiny-skia rasterizes).
//!
//! The view follows the ego. Drawn: grass, the main road and the ramp, every vehicle as a 5 m × 2 m
//! box, and around every vehicle a circle of radius R_safe/2 (two circles overlap exactly when
//! the centre distance is below R_safe). The ego is blue, orange while the filter modifies ū and
//! red on a step where no α made the constraint set non-empty.

use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

use crate::filter::Vec2;
use crate::world::Lane;
use crate::world::Simulator;

pub const WIDTH: u32 = 800;
pub const HEIGHT: u32 = 240;
/// Pixels per metre.
const SCALE: f32 = 4.0;
const LANE_WIDTH: f32 = 4.0;

fn paint(rgb: [u8; 3]) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color_rgba8(rgb[0], rgb[1], rgb[2], 255);
    p.anti_alias = true;
    p
}

/// Renders the current state; returns HEIGHT × WIDTH × 3 bytes (row-major RGB).
pub fn render(sim: &Simulator) -> Vec<u8> {
    let mut pm = Pixmap::new(WIDTH, HEIGHT).expect("non-zero static size");
    pm.fill(Color::from_rgba8(96, 140, 80, 255));
    let road = sim.road();
    let ego_pos = sim.ego().position(road);
    // World (x right, y up) to pixels: the ego a third from the left, the main road 35 % from the top.
    let origin = (
        ego_pos.x as f32 - WIDTH as f32 / SCALE / 3.0,
        HEIGHT as f32 * 0.35,
    );
    let to_px = |p: Vec2| {
        (
            (p.x as f32 - origin.0) * SCALE,
            origin.1 - p.y as f32 * SCALE,
        )
    };
    let id = Transform::identity();

    // Main road: a band along y = 0.
    let asphalt = paint([70, 70, 74]);
    if let Some(r) = Rect::from_xywh(
        0.0,
        origin.1 - LANE_WIDTH / 2.0 * SCALE,
        WIDTH as f32,
        LANE_WIDTH * SCALE,
    ) {
        pm.fill_rect(r, &asphalt, id, None);
    }
    // Ramp: a band along its direction for s < 0, drawn as a thick line.
    let ramp_far = road.position(Lane::Ramp, -400.0, 0.0);
    let mut pb = PathBuilder::new();
    let (a, b) = (to_px(ramp_far), to_px(Vec2::zeros()));
    pb.move_to(a.0, a.1);
    pb.line_to(b.0, b.1);
    if let Some(path) = pb.finish() {
        pm.stroke_path(
            &path,
            &asphalt,
            &Stroke {
                width: LANE_WIDTH * SCALE,
                ..Stroke::default()
            },
            id,
            None,
        );
    }
    // End of the merge zone.
    let end = to_px(Vec2::new(sim.scenario().road.merge_end, 0.0));
    if let Some(r) = Rect::from_xywh(
        end.0 - 1.0,
        origin.1 - LANE_WIDTH / 2.0 * SCALE,
        2.0,
        LANE_WIDTH * SCALE,
    ) {
        pm.fill_rect(r, &paint([240, 240, 240]), id, None);
    }

    let last = sim.last();
    let ego_colour = if !last.filter.feasible {
        [220, 40, 40]
    } else if last.filter.active {
        [245, 150, 30]
    } else {
        [40, 110, 230]
    };
    let r_half = sim.scenario().filter.r_safe as f32 / 2.0 * SCALE;
    let len = sim.scenario().road.vehicle_length as f32;
    let ring = Stroke {
        width: 1.5,
        ..Stroke::default()
    };
    let vehicles = std::iter::once((sim.ego(), ego_colour))
        .chain(sim.others().iter().map(|v| (v, [225, 225, 225])));
    for (v, colour) in vehicles {
        let c = to_px(v.position(road));
        let t = v.tangent(road);
        let (tx, ty) = (t.x as f32, -(t.y as f32));
        let (nx, ny) = (-ty, tx);
        let (hl, hw) = (len / 2.0 * SCALE, 1.0 * SCALE);
        let mut pb = PathBuilder::new();
        pb.move_to(c.0 + tx * hl + nx * hw, c.1 + ty * hl + ny * hw);
        pb.line_to(c.0 - tx * hl + nx * hw, c.1 - ty * hl + ny * hw);
        pb.line_to(c.0 - tx * hl - nx * hw, c.1 - ty * hl - ny * hw);
        pb.line_to(c.0 + tx * hl - nx * hw, c.1 + ty * hl - ny * hw);
        pb.close();
        if let Some(path) = pb.finish() {
            pm.fill_path(&path, &paint(colour), FillRule::Winding, id, None);
        }
        if let Some(circle) = PathBuilder::from_circle(c.0, c.1, r_half) {
            pm.stroke_path(&circle, &paint(colour), &ring, id, None);
        }
    }
    // RGBA (premultiplied, all opaque here) to RGB.
    pm.data()
        .chunks_exact(4)
        .flat_map(|px| [px[0], px[1], px[2]])
        .collect()
}

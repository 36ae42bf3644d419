//! Frame format and geometry of the renderer.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use glam::{DMat3, DVec3};
use ocular_render::*;

fn state(right: DMat3, left: DMat3) -> FrameState {
    let centre = [DVec3::new(0.08, 1.05, 0.03), DVec3::new(0.08, 1.05, -0.03)];
    FrameState {
        time: 0.5,
        eye_rotation: [right, left],
        eye_centre: centre,
        pog: [centre[0] + right * DVec3::X, centre[1] + left * DVec3::X],
        target: DVec3::new(1.08, 1.05, 0.0),
        activations: [
            "rLR", "rMR", "rSR", "rIR", "rSO", "rIO", "lLR", "lMR", "lSR", "lIR", "lSO", "lIO",
        ]
        .iter()
        .enumerate()
        .map(|(i, n)| (n.to_string(), i as f64 / 11.0))
        .collect(),
        deviation_deg: [1.0, 2.0],
    }
}

/// Right-eye abduction: the gaze turns toward +z, i.e. a negative rotation about y.
fn abduct_right(deg: f64) -> DMat3 {
    DMat3::from_rotation_y(-deg.to_radians())
}

#[test]
fn frames_are_rgb_of_the_documented_size() {
    let img = render(&state(DMat3::IDENTITY, DMat3::IDENTITY));
    assert_eq!((img.width, img.height), (WIDTH, HEIGHT));
    assert_eq!(img.rgb.len(), (WIDTH * HEIGHT * 3) as usize);
    assert!(img.rgb.iter().any(|&v| v < 50), "something dark is drawn");
}

#[test]
fn abducting_the_right_eye_moves_its_pupil_toward_the_right_edge() {
    let rest = pupil_position(&state(DMat3::IDENTITY, DMat3::IDENTITY), 0);
    let turned = pupil_position(&state(abduct_right(20.0), DMat3::IDENTITY), 0);
    assert!(turned.x > rest.x + 10, "{rest:?} -> {turned:?}");
    // And the black pupil is drawn there.
    let img = render(&state(abduct_right(20.0), DMat3::IDENTITY));
    assert_eq!(img.pixel(turned.x as u32, turned.y as u32 + 4), [0, 0, 0]);
}

#[test]
fn elevation_moves_the_pupil_up() {
    let up = DMat3::from_rotation_z(15f64.to_radians());
    let rest = pupil_position(&state(DMat3::IDENTITY, DMat3::IDENTITY), 1);
    let raised = pupil_position(&state(DMat3::IDENTITY, up), 1);
    assert!(raised.y < rest.y - 8, "{rest:?} -> {raised:?}");
}

#[test]
fn torsion_turns_the_iris_mark() {
    let a = render(&state(DMat3::IDENTITY, DMat3::IDENTITY));
    let b = render(&state(
        DMat3::from_rotation_x(30f64.to_radians()),
        DMat3::IDENTITY,
    ));
    let differs = (0..FRONT_HEIGHT)
        .flat_map(|y| (FRONT_WIDTH / 2..FRONT_WIDTH).map(move |x| (x, y)))
        .filter(|&(x, y)| a.pixel(x, y) != b.pixel(x, y))
        .count();
    assert!(differs > 10, "{differs} pixels changed");
}

#[test]
fn mirrored_eyes_draw_a_mirrored_front_view() {
    // Mirror z → −z: a rotation R becomes M R M with M = diag(1, 1, −1).
    let m = DMat3::from_diagonal(DVec3::new(1.0, 1.0, -1.0));
    let r = DMat3::from_rotation_x(0.2) * abduct_right(17.0) * DMat3::from_rotation_z(0.15);
    let img = render(&state(r, m * r * m));
    let mut differ = 0;
    let mut total = 0;
    // Skip the label row; compare each front-view pixel with its mirror image.
    // The eyes sit symmetrically about the column x = FRONT_WIDTH / 2.
    let axis = FRONT_WIDTH / 2;
    for y in 20..FRONT_HEIGHT {
        for x in 1..FRONT_WIDTH {
            total += 1;
            differ += (img.pixel(x, y) != img.pixel(2 * axis - x, y)) as usize;
        }
    }
    assert!(
        differ * 100 < total,
        "{differ} of {total} pixels break the symmetry"
    );
}

#[test]
fn the_gif_has_one_frame_per_step() {
    let frames: Vec<Image> = (0..7)
        .map(|k| render(&state(abduct_right(3.0 * k as f64), DMat3::IDENTITY)))
        .collect();
    let path = std::env::temp_dir().join(format!("ocular-render-{}.gif", std::process::id()));
    write_gif(&path, &frames, 100.0).unwrap();
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut dec = opts.read_info(std::fs::File::open(&path).unwrap()).unwrap();
    let mut n = 0;
    while let Some(f) = dec.read_next_frame().unwrap() {
        assert_eq!((f.width as u32, f.height as u32), (WIDTH, HEIGHT));
        assert_eq!(f.delay, 1, "100 fps = 1 cs per frame");
        n += 1;
    }
    assert_eq!(n, 7);
    let _ = std::fs::remove_file(path);
}

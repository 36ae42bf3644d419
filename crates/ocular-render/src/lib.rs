//! Software rendering of the eye plant — no display, no GPU.
//!
//! A frame shows, for one instant: a front view of both eyes as the subject
//! would see them from behind (screen right = the subject's right), with globe,
//! iris and pupil placed by each eye's actual orientation and a mark on the
//! iris along the eye's own vertical axis, so torsion shows; a top view with
//! both lines of sight, the points of gaze and the target; the twelve
//! activations as bars; time and deviation angles as text.
//!
//! Drawing uses `embedded-graphics` primitives and its built-in bitmap font
//! on an RGB buffer; GIF and PNG encoding use the `gif` and `png` crates.

use std::io::Write;

use embedded_graphics::mono_font::ascii::FONT_6X10;
use embedded_graphics::mono_font::MonoTextStyle;
use embedded_graphics::pixelcolor::Rgb888;
use embedded_graphics::prelude::*;
use embedded_graphics::primitives::{
    Circle, Line, PrimitiveStyle, PrimitiveStyleBuilder, Rectangle,
};
use embedded_graphics::text::Text;
use glam::{DMat3, DVec3};
use thiserror::Error;

/// Frame width, px.
pub const WIDTH: u32 = 480;
/// Frame height, px.
pub const HEIGHT: u32 = 320;
/// Width of the front-view panel, px (the front view spans `0..FRONT_WIDTH × 0..FRONT_HEIGHT`).
pub const FRONT_WIDTH: u32 = 320;
/// Height of the front-view panel, px.
pub const FRONT_HEIGHT: u32 = 160;
const GLOBE_RADIUS: i32 = 55;
const EYE_SPACING: i32 = 70;

/// Errors of rendering and encoding.
#[derive(Debug, Error)]
pub enum RenderError {
    /// Writing the file failed.
    #[error("writing {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The encoder failed.
    #[error("encoding: {0}")]
    Encode(String),
    /// Nothing to encode.
    #[error("no frames")]
    NoFrames,
}

/// What one frame shows. Positions in the model's ground frame (m): x forward,
/// y up, z to the subject's right. Index 0 is the right eye, 1 the left eye.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameState {
    /// Time, s.
    pub time: f64,
    /// Orientation of each eye body in ground.
    pub eye_rotation: [DMat3; 2],
    /// Centre of each eye, m.
    pub eye_centre: [DVec3; 2],
    /// Point of gaze of each eye, m.
    pub pog: [DVec3; 2],
    /// Target position, m.
    pub target: DVec3,
    /// Muscle names and activations in [0, 1], in model order.
    pub activations: Vec<(String, f64)>,
    /// Deviation angle of each eye, degrees.
    pub deviation_deg: [f64; 2],
}

/// An RGB image, row-major, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Pixels, `height × width × 3` bytes.
    pub rgb: Vec<u8>,
}

impl Image {
    fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            rgb: vec![255; (width * height * 3) as usize],
        }
    }

    /// The pixel at (x, y).
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = ((y * self.width + x) * 3) as usize;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Writes the image as PNG.
    pub fn write_png(&self, path: &std::path::Path) -> Result<(), RenderError> {
        let io = |source| RenderError::Io {
            path: path.display().to_string(),
            source,
        };
        let file = std::fs::File::create(path).map_err(io)?;
        let mut enc = png::Encoder::new(std::io::BufWriter::new(file), self.width, self.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc
            .write_header()
            .map_err(|e| RenderError::Encode(e.to_string()))?;
        w.write_image_data(&self.rgb)
            .map_err(|e| RenderError::Encode(e.to_string()))
    }
}

impl OriginDimensions for Image {
    fn size(&self) -> Size {
        Size::new(self.width, self.height)
    }
}

impl DrawTarget for Image {
    type Color = Rgb888;
    type Error = std::convert::Infallible;

    fn draw_iter<I>(&mut self, pixels: I) -> Result<(), Self::Error>
    where
        I: IntoIterator<Item = Pixel<Self::Color>>,
    {
        for Pixel(p, c) in pixels {
            if p.x >= 0 && p.y >= 0 && (p.x as u32) < self.width && (p.y as u32) < self.height {
                let i = ((p.y as u32 * self.width + p.x as u32) * 3) as usize;
                self.rgb[i] = c.r();
                self.rgb[i + 1] = c.g();
                self.rgb[i + 2] = c.b();
            }
        }
        Ok(())
    }
}

/// Screen position of each eye's globe centre in the front view (right eye on the right).
pub fn front_centres() -> [Point; 2] {
    let cx = FRONT_WIDTH as i32 / 2;
    let cy = FRONT_HEIGHT as i32 / 2 + 5;
    [
        Point::new(cx + EYE_SPACING, cy),
        Point::new(cx - EYE_SPACING, cy),
    ]
}

/// Screen position of eye `e`'s pupil centre in the front view.
pub fn pupil_position(s: &FrameState, e: usize) -> Point {
    let g = s.eye_rotation[e] * DVec3::X;
    let c = front_centres()[e];
    let r = GLOBE_RADIUS as f64;
    Point::new(
        c.x + (r * g.z).round() as i32,
        c.y - (r * g.y).round() as i32,
    )
}

fn style(stroke: Rgb888, width: u32, fill: Option<Rgb888>) -> PrimitiveStyle<Rgb888> {
    let b = PrimitiveStyleBuilder::new()
        .stroke_color(stroke)
        .stroke_width(width);
    match fill {
        Some(f) => b.fill_color(f).build(),
        None => b.build(),
    }
}

fn circle(img: &mut Image, c: Point, r: i32, st: PrimitiveStyle<Rgb888>) {
    let _ = Circle::with_center(c, (2 * r + 1) as u32)
        .into_styled(st)
        .draw(img);
}

fn line(img: &mut Image, a: Point, b: Point, color: Rgb888, w: u32) {
    let _ = Line::new(a, b)
        .into_styled(PrimitiveStyle::with_stroke(color, w))
        .draw(img);
}

fn text(img: &mut Image, s: &str, p: Point, color: Rgb888) {
    let _ = Text::new(s, p, MonoTextStyle::new(&FONT_6X10, color)).draw(img);
}

/// Draws one frame.
pub fn render(s: &FrameState) -> Image {
    let mut img = Image::new(WIDTH, HEIGHT);
    let grey = Rgb888::new(150, 150, 150);
    let dark = Rgb888::new(40, 40, 40);
    // Panel frames.
    let _ = Rectangle::new(Point::new(0, 0), Size::new(FRONT_WIDTH, FRONT_HEIGHT))
        .into_styled(PrimitiveStyle::with_fill(Rgb888::new(235, 238, 242)))
        .draw(&mut img);

    // Front view: globe, iris, pupil, torsion mark.
    for e in 0..2 {
        let c = front_centres()[e];
        circle(
            &mut img,
            c,
            GLOBE_RADIUS,
            style(grey, 1, Some(Rgb888::WHITE)),
        );
        let g = s.eye_rotation[e] * DVec3::X;
        if g.x > 0.0 {
            let p = pupil_position(s, e);
            let iris = (0.42 * GLOBE_RADIUS as f64) as i32;
            circle(
                &mut img,
                p,
                iris,
                style(Rgb888::new(40, 90, 160), 1, Some(Rgb888::new(70, 130, 200))),
            );
            circle(
                &mut img,
                p,
                (0.17 * GLOBE_RADIUS as f64) as i32,
                style(Rgb888::BLACK, 1, Some(Rgb888::BLACK)),
            );
            // The eye's own "up" axis, projected: its tilt is the torsion.
            let up = s.eye_rotation[e] * DVec3::Y;
            let (dx, dy) = (up.z, -up.y);
            let n = (dx * dx + dy * dy).sqrt().max(1e-9);
            let tip = Point::new(
                p.x + (iris as f64 * dx / n).round() as i32,
                p.y + (iris as f64 * dy / n).round() as i32,
            );
            line(&mut img, p, tip, Rgb888::new(250, 200, 40), 3);
        }
    }
    text(
        &mut img,
        "L",
        Point::new(front_centres()[1].x - 3, 12),
        dark,
    );
    text(
        &mut img,
        "R",
        Point::new(front_centres()[0].x - 3, 12),
        dark,
    );

    // Top view: x forward is up the screen, z right is right.
    let origin = Point::new(FRONT_WIDTH as i32 / 2, HEIGHT as i32 - 14);
    let mid = 0.5 * (s.eye_centre[0] + s.eye_centre[1]);
    let to_screen = |p: DVec3| -> Point {
        let d = p - mid;
        Point::new(
            origin.x + (d.z * 380.0).round() as i32,
            origin.y - (d.x * 125.0).round() as i32,
        )
    };
    line(
        &mut img,
        Point::new(0, FRONT_HEIGHT as i32),
        Point::new(FRONT_WIDTH as i32, FRONT_HEIGHT as i32),
        grey,
        1,
    );
    let colours = [Rgb888::new(200, 60, 60), Rgb888::new(60, 120, 200)];
    for ((centre, pog), colour) in s.eye_centre.iter().zip(&s.pog).zip(colours) {
        let a = to_screen(*centre);
        let b = to_screen(*pog);
        line(&mut img, a, b, colour, 1);
        circle(&mut img, a, 3, style(dark, 1, Some(dark)));
        circle(&mut img, b, 2, style(colour, 1, Some(colour)));
    }
    let t = to_screen(s.target);
    line(
        &mut img,
        t + Point::new(-5, -5),
        t + Point::new(5, 5),
        Rgb888::new(20, 150, 60),
        2,
    );
    line(
        &mut img,
        t + Point::new(-5, 5),
        t + Point::new(5, -5),
        Rgb888::new(20, 150, 60),
        2,
    );
    text(
        &mut img,
        "top view",
        Point::new(4, FRONT_HEIGHT as i32 + 12),
        dark,
    );

    // Activations and text.
    let x0 = FRONT_WIDTH as i32 + 36;
    text(
        &mut img,
        &format!("t = {:.2} s", s.time),
        Point::new(FRONT_WIDTH as i32 + 8, 14),
        dark,
    );
    text(
        &mut img,
        &format!(
            "dev R {:.1} L {:.1} deg",
            s.deviation_deg[0], s.deviation_deg[1]
        ),
        Point::new(FRONT_WIDTH as i32 + 8, 28),
        dark,
    );
    // Names of up to four characters (the paper's rLR …) beside their bars,
    // longer ones above them.
    let beside = s.activations.iter().all(|(n, _)| n.chars().count() <= 4);
    let (bar_x, bar_dy, bar_w, bar_h) = if beside {
        (x0, 0, 110, 10)
    } else {
        (FRONT_WIDTH as i32 + 8, 11, 140, 8)
    };
    for (i, (name, a)) in s.activations.iter().enumerate() {
        let y = 48 + 21 * i as i32;
        text(
            &mut img,
            name,
            Point::new(FRONT_WIDTH as i32 + 8, y + 8),
            dark,
        );
        let _ = Rectangle::new(Point::new(bar_x, y + bar_dy), Size::new(bar_w, bar_h))
            .into_styled(style(grey, 1, None))
            .draw(&mut img);
        let w = (a.clamp(0.0, 1.0) * bar_w as f64).round() as u32;
        if w > 0 {
            let colour = if name.starts_with('r') {
                colours[0]
            } else {
                colours[1]
            };
            let _ = Rectangle::new(Point::new(bar_x, y + bar_dy), Size::new(w, bar_h))
                .into_styled(PrimitiveStyle::with_fill(colour))
                .draw(&mut img);
        }
    }
    img
}

/// Writes frames as an animated GIF at `fps` frames per second (looping).
pub fn write_gif(path: &std::path::Path, frames: &[Image], fps: f64) -> Result<(), RenderError> {
    let first = frames.first().ok_or(RenderError::NoFrames)?;
    let io = |source| RenderError::Io {
        path: path.display().to_string(),
        source,
    };
    let file = std::fs::File::create(path).map_err(io)?;
    let mut w = std::io::BufWriter::new(file);
    {
        let mut enc = gif::Encoder::new(&mut w, first.width as u16, first.height as u16, &[])
            .map_err(|e| RenderError::Encode(e.to_string()))?;
        enc.set_repeat(gif::Repeat::Infinite)
            .map_err(|e| RenderError::Encode(e.to_string()))?;
        let delay = (100.0 / fps.max(0.01)).round().clamp(1.0, 65535.0) as u16;
        for f in frames {
            let mut frame = gif::Frame::from_rgb_speed(f.width as u16, f.height as u16, &f.rgb, 10);
            frame.delay = delay;
            enc.write_frame(&frame)
                .map_err(|e| RenderError::Encode(e.to_string()))?;
        }
    }
    w.flush().map_err(io)
}

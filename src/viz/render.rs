//! Ray-cast frames of a [`QuadrupedSim`]: one primary ray per pixel through
//! [`crate::sim::camera`], Lambert shading under a directional light with a shadow ray per lit
//! pixel, a checkerboard ground so that motion is visible, one colour per leg and for the
//! trunk, a sky gradient, and optional overlays (feet in contact, commanded vs actual velocity
//! arrows, a caption line).
//!
//! Deterministic: every pixel is computed on its own from the scene, so the same scene and
//! camera give the same bytes whatever the thread count.

use rapier3d::parry::query::Ray;
use rapier3d::prelude::Vector;

use super::image::{Image, Rgb};
use crate::sim::QuadrupedSim;
use crate::sim::camera::{Camera, Hit, HitKind, Scene};

/// Leg colours in leg order FR, FL, RR, RL (red, green, blue, orange).
pub const LEG_COLORS: [Rgb; 4] = [[214, 56, 48], [60, 170, 70], [52, 100, 214], [238, 150, 30]];
/// Trunk colour.
pub const TRUNK_COLOR: Rgb = [70, 74, 86];
/// Commanded-velocity arrow colour.
pub const COMMAND_COLOR: Rgb = [40, 230, 90];
/// Actual-velocity arrow colour.
pub const VELOCITY_COLOR: Rgb = [250, 220, 40];

/// A camera that follows the robot from behind and to the left, looking at the base.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FollowCamera {
    /// Horizontal distance from the base, m (default 1.5).
    pub distance: f32,
    /// Height above the base, m (default 0.6).
    pub height: f32,
    /// Angle of the camera from straight behind, towards the robot's left, rad (default 0.6).
    pub azimuth: f32,
    /// Fraction of the way the view moves toward its target per frame, in (0, 1]
    /// (default 0.15; 1 = no smoothing).
    pub smoothing: f32,
}

impl Default for FollowCamera {
    fn default() -> Self {
        FollowCamera { distance: 1.5, height: 0.6, azimuth: 0.6, smoothing: 0.15 }
    }
}

/// Where the camera is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum View {
    /// Follow the robot ([`FollowCamera`]).
    Follow(FollowCamera),
    /// A fixed camera (its width and height are replaced by the config's).
    Fixed(Camera),
}

/// Everything that decides how a frame looks.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderConfig {
    /// Image width, pixels (default 320).
    pub width: usize,
    /// Image height, pixels (default 240).
    pub height: usize,
    /// Vertical field of view, degrees (default 60).
    pub fov_y_deg: f32,
    /// The camera (default a [`FollowCamera`]).
    pub view: View,
    /// Direction toward the light, world frame (normalized on use; default (−0.4, 0.3, 0.85)).
    pub light_dir: Vector,
    /// Ambient fraction of the light, 0..1 (default 0.35).
    pub ambient: f32,
    /// Cast a shadow ray per lit pixel (default true).
    pub shadows: bool,
    /// Side of a ground checker square, m (default 0.5).
    pub checker: f32,
    /// Rays stop here, m (default 60).
    pub far: f32,
    /// Fog distance: colours fade toward the horizon by `1 − exp(−d/fog)` (default 30 m).
    pub fog: f32,
    /// Mark feet in contact with a white dot (default true).
    pub contacts: bool,
    /// Draw commanded (green) and actual (yellow) base velocity arrows on the ground
    /// (default true; the commanded one needs [`Overlay::command`]).
    pub velocity_arrows: bool,
}

impl Default for RenderConfig {
    fn default() -> Self {
        RenderConfig {
            width: 320,
            height: 240,
            fov_y_deg: 60.0,
            view: View::Follow(FollowCamera::default()),
            light_dir: Vector::new(-0.4, 0.3, 0.85),
            ambient: 0.35,
            shadows: true,
            checker: 0.5,
            far: 60.0,
            fog: 30.0,
            contacts: true,
            velocity_arrows: true,
        }
    }
}

/// Per-frame information drawn over the scene.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overlay {
    /// The commanded `(vx, vy, yaw rate)` in the base's heading frame.
    pub command: Option<[f32; 3]>,
    /// A caption line drawn at the top-left.
    pub caption: Option<String>,
}

/// Renders frames, keeping the follow camera's smoothed state between them.
#[derive(Clone, Debug)]
pub struct Renderer {
    /// How frames look.
    pub config: RenderConfig,
    /// Smoothed (look-at point, heading) of the follow camera.
    view_state: Option<(Vector, f32)>,
}

impl Renderer {
    /// A renderer with `config`.
    pub fn new(config: RenderConfig) -> Self {
        Renderer { config, view_state: None }
    }

    /// Forgets the follow camera's smoothing, so the next frame snaps to the robot (after a
    /// reset).
    pub fn reset_view(&mut self) {
        self.view_state = None;
    }

    /// The camera for the next frame of `sim` (advances the follow camera's smoothing).
    pub fn camera(&mut self, sim: &QuadrupedSim) -> Camera {
        let c = &self.config;
        match c.view {
            View::Fixed(cam) => Camera { width: c.width, height: c.height, ..cam },
            View::Follow(f) => {
                let base = sim.base_state();
                let fwd = base.orientation * Vector::X;
                let yaw = fwd.y.atan2(fwd.x);
                let (mut target, mut heading) = (base.position, yaw);
                if let Some((t0, h0)) = self.view_state {
                    let a = f.smoothing.clamp(1e-3, 1.0);
                    target = t0 + (target - t0) * a;
                    heading = h0 + wrap_angle(yaw - h0) * a;
                }
                self.view_state = Some((target, heading));
                // behind (−x of the heading) and to the left (+y), raised
                let ang = heading + std::f32::consts::PI - f.azimuth;
                let eye = target + Vector::new(f.distance * ang.cos(), f.distance * ang.sin(), f.height);
                Camera::look_at(eye, target, c.fov_y_deg, c.width, c.height)
            }
        }
    }

    /// Renders the next frame of `sim` from [`Renderer::camera`].
    pub fn render(&mut self, sim: &QuadrupedSim, overlay: &Overlay) -> Image {
        let cam = self.camera(sim);
        render_frame(sim, &cam, &self.config, overlay)
    }
}

fn wrap_angle(a: f32) -> f32 {
    let tau = std::f32::consts::TAU;
    a - tau * ((a + std::f32::consts::PI) / tau).floor()
}

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

fn to_f(c: Rgb) -> [f32; 3] {
    [c[0] as f32, c[1] as f32, c[2] as f32]
}

fn to_rgb(c: [f32; 3]) -> Rgb {
    c.map(|v| v.round().clamp(0.0, 255.0) as u8)
}

const HORIZON: [f32; 3] = [214.0, 228.0, 242.0];
const ZENITH: [f32; 3] = [78.0, 128.0, 200.0];

fn sky(dir: Vector) -> [f32; 3] {
    mix(HORIZON, ZENITH, dir.z.clamp(0.0, 1.0).sqrt())
}

/// The colour of one pixel whose primary ray is `ray` and whose hit is `hit`.
fn shade(scene: &Scene<'_>, cfg: &RenderConfig, light: Vector, ray: &Ray, hit: &Hit) -> Rgb {
    let albedo = match hit.kind {
        HitKind::Nothing => return to_rgb(sky(ray.dir)),
        HitKind::Ground => {
            // the checkerboard lies in the plane the surface mostly faces (step tops, risers and
            // box sides all get squares); the point is nudged into the surface so that faces
            // lying on a checker line do not flicker
            let n = hit.normal;
            let p = ray.origin + ray.dir * hit.distance - n * 1e-3;
            let s = cfg.checker.max(1e-3);
            let (a, b) = if n.z.abs() >= n.x.abs().max(n.y.abs()) {
                (p.x, p.y)
            } else if n.x.abs() >= n.y.abs() {
                (p.y, p.z)
            } else {
                (p.x, p.z)
            };
            let odd = ((a / s).floor() as i64 + (b / s).floor() as i64) & 1 == 1;
            let c = if odd { [150.0, 146.0, 136.0] } else { [196.0, 192.0, 180.0] };
            // vertical faces a little warmer, so that risers read apart from treads
            if n.z.abs() < 0.5 { [c[0] * 0.95, c[1] * 0.88, c[2] * 0.8] } else { c }
        }
        HitKind::Robot { leg: Some(l), .. } => to_f(LEG_COLORS[l % LEG_COLORS.len()]),
        HitKind::Robot { leg: None, .. } => to_f(TRUNK_COLOR),
    };
    let n = hit.normal;
    let mut lambert = n.dot(light).max(0.0);
    if cfg.shadows && lambert > 0.0 {
        let p = ray.origin + ray.dir * hit.distance + n * 2e-3;
        if scene.occluded(&Ray::new(p, light), cfg.far) {
            lambert = 0.0;
        }
    }
    let k = cfg.ambient + (1.0 - cfg.ambient) * lambert;
    let lit = albedo.map(|a| a * k);
    let fog = 1.0 - (-hit.distance / cfg.fog.max(1e-3)).exp();
    to_rgb(mix(lit, HORIZON, fog))
}

/// One frame of `sim` seen by `camera` (its width and height), shaded as `cfg` says, with
/// `overlay` drawn on top.
pub fn render_frame(sim: &QuadrupedSim, camera: &Camera, cfg: &RenderConfig, overlay: &Overlay) -> Image {
    let scene = Scene::new(sim);
    let light = if cfg.light_dir.length_squared() > 0.0 { cfg.light_dir.normalize() } else { Vector::Z };
    let mut px = vec![[0u8; 3]; camera.width * camera.height];
    scene.shade_rows(camera, cfg.far, &mut px, |_, _, ray, hit| shade(&scene, cfg, light, ray, hit));
    let mut im = Image { width: camera.width, height: camera.height, rgb: px.into_iter().flatten().collect() };
    draw_overlay(&mut im, sim, camera, cfg, overlay);
    im
}

fn draw_overlay(im: &mut Image, sim: &QuadrupedSim, camera: &Camera, cfg: &RenderConfig, overlay: &Overlay) {
    let base = sim.base_state();
    let ground = sim.terrain().height(base.position.x, base.position.y) + 0.01;
    if cfg.velocity_arrows {
        let o = Vector::new(base.position.x, base.position.y, ground);
        let fwd = base.orientation * Vector::X;
        let yaw = fwd.y.atan2(fwd.x);
        let mut arrow = |v: Vector, c: Rgb| {
            if let (Some(a), Some(b)) = (camera.project(o), camera.project(o + v)) {
                im.arrow(a.0, a.1, b.0, b.1, 2.0, 7.0, c);
            }
        };
        if let Some(cmd) = overlay.command {
            let (s, co) = yaw.sin_cos();
            arrow(Vector::new(co * cmd[0] - s * cmd[1], s * cmd[0] + co * cmd[1], 0.0), COMMAND_COLOR);
        }
        arrow(Vector::new(base.lin_vel.x, base.lin_vel.y, 0.0), VELOCITY_COLOR);
    }
    if cfg.contacts {
        let feet = sim.feet_pos_world();
        for (p, on) in feet.iter().zip(sim.foot_contacts()) {
            if on && let Some((x, y)) = camera.project(*p) {
                im.disc(x, y, 3.5, [20, 20, 20]);
                im.disc(x, y, 2.5, [255, 255, 255]);
            }
        }
    }
    if let Some(text) = &overlay.caption {
        let w = super::font::text_width(text, 1) as i64;
        im.fill_rect(2, 2, w + 4, 11, [255, 255, 255]);
        im.text(4, 4, text, 1, [20, 20, 20]);
    }
}

//! Pinhole and orthographic cameras (DESIGN §4). Row 0 is the top of the image; the ray of
//! pixel (x, y) passes through the pixel centre (x + 0.5, y + 0.5).

use crate::error::{invalid, Result};

/// How rays leave the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Projection {
    /// Rays from the eye through the image plane; vertical field of view in degrees.
    Perspective {
        /// Vertical field of view, degrees in (0, 180).
        fov_y: f64,
    },
    /// Parallel rays along the view direction from a plane through the eye.
    Orthographic {
        /// World height of the view.
        height: f64,
    },
}

/// A look-at camera with its orthonormal basis.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    eye: [f64; 3],
    target: [f64; 3],
    up: [f64; 3],
    projection: Projection,
    width: usize,
    height: usize,
    forward: [f64; 3],
    right: [f64; 3],
    true_up: [f64; 3],
    /// Half the view's extent at unit distance: `tan(fov_y / 2)` (perspective) or half the
    /// view height (orthographic), computed once instead of per pixel.
    half_h: f64,
    /// `width / height`, likewise.
    aspect: f64,
}

pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
pub(crate) fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}
fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

fn finite3(field: &str, v: [f64; 3]) -> Result<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(invalid(field, format!("{v:?}: components must be finite")))
    }
}

impl Camera {
    /// A look-at camera. Errors name the field: `camera.eye == camera.target`, `camera.up`
    /// parallel to the view, zero image size, field of view outside (0, 180).
    pub fn new(
        eye: [f64; 3],
        target: [f64; 3],
        up: [f64; 3],
        projection: Projection,
        width: usize,
        height: usize,
    ) -> Result<Self> {
        finite3("camera.eye", eye)?;
        finite3("camera.target", target)?;
        finite3("camera.up", up)?;
        if width == 0 || height == 0 {
            return Err(invalid(
                "camera.width/height",
                format!("{width}×{height}: the image must have at least one pixel"),
            ));
        }
        if width > 1 << 16 || height > 1 << 16 {
            return Err(invalid("camera.width/height", format!("{width}×{height}: at most 65536 per side")));
        }
        match projection {
            Projection::Perspective { fov_y } if !(fov_y > 0.0 && fov_y < 180.0) => {
                return Err(invalid("camera.fov_y", format!("{fov_y:?}: must lie in (0, 180) degrees")));
            }
            Projection::Orthographic { height } if !(height.is_finite() && height > 0.0) => {
                return Err(invalid(
                    "camera.height",
                    format!("{height}: orthographic view height must be finite and > 0"),
                ));
            }
            _ => {}
        }
        let view = sub(target, eye);
        let len = norm(view);
        if len == 0.0 || !len.is_finite() {
            return Err(invalid("camera.target", "eye and target coincide: there is no view direction"));
        }
        let forward = scale(view, 1.0 / len);
        let up_len = norm(up);
        if up_len == 0.0 {
            return Err(invalid("camera.up", "is the zero vector"));
        }
        let r = cross(forward, scale(up, 1.0 / up_len));
        let rl = norm(r);
        if rl < 1e-9 {
            return Err(invalid("camera.up", format!("{up:?} is parallel to the view direction {forward:?}")));
        }
        let right = scale(r, 1.0 / rl);
        let true_up = cross(right, forward);
        let half_h = match projection {
            Projection::Perspective { fov_y } => (fov_y.to_radians() / 2.0).tan(),
            Projection::Orthographic { height } => height / 2.0,
        };
        let aspect = width as f64 / height as f64;
        Ok(Camera { eye, target, up, projection, width, height, forward, right, true_up, half_h, aspect })
    }

    /// Frames a world box: orbit around its centre by `yaw` (about +z, from +x towards +y) and
    /// `pitch` (elevation above the xy plane), both in degrees, with +z up. `distance` is in
    /// units of the box's bounding-sphere radius; `None` fits the sphere into the view with a
    /// 10 % margin.
    #[allow(clippy::too_many_arguments)]
    pub fn orbit(
        bounds: ([f64; 3], [f64; 3]),
        yaw: f64,
        pitch: f64,
        distance: Option<f64>,
        fov_y: f64,
        width: usize,
        height: usize,
    ) -> Result<Self> {
        if !yaw.is_finite() || !pitch.is_finite() || !(-90.0..=90.0).contains(&pitch) {
            return Err(invalid(
                "orbit.yaw/pitch",
                format!("yaw {yaw:?}, pitch {pitch:?}: finite, pitch in [−90, 90]"),
            ));
        }
        if !(fov_y > 0.0 && fov_y < 180.0) {
            return Err(invalid("camera.fov_y", format!("{fov_y:?}: must lie in (0, 180) degrees")));
        }
        let (lo, hi) = bounds;
        let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, (lo[2] + hi[2]) / 2.0];
        let radius = norm(sub(hi, lo)) / 2.0;
        let fit = 1.1 / (fov_y.to_radians() / 2.0).sin();
        let dist = distance.unwrap_or(fit);
        if !(dist.is_finite() && dist > 0.0) {
            return Err(invalid("orbit.distance", format!("{dist:?}: must be finite and > 0")));
        }
        let (y, p) = (yaw.to_radians(), pitch.to_radians());
        let dir = [p.cos() * y.cos(), p.cos() * y.sin(), p.sin()];
        let eye = [
            centre[0] + dir[0] * dist * radius,
            centre[1] + dir[1] * dist * radius,
            centre[2] + dir[2] * dist * radius,
        ];
        // At the poles +z is parallel to the view: use the yaw direction as up instead.
        let up = if pitch.abs() > 89.999 { [-y.cos(), -y.sin(), 0.0] } else { [0.0, 0.0, 1.0] };
        Camera::new(eye, centre, up, Projection::Perspective { fov_y }, width, height)
    }

    /// Image width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Image height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Eye position.
    pub fn eye(&self) -> [f64; 3] {
        self.eye
    }
    /// Look-at target.
    pub fn target(&self) -> [f64; 3] {
        self.target
    }
    /// The up vector as given.
    pub fn up(&self) -> [f64; 3] {
        self.up
    }
    /// The projection.
    pub fn projection(&self) -> Projection {
        self.projection
    }

    /// The same camera at another image size.
    pub fn with_size(&self, width: usize, height: usize) -> Result<Self> {
        Camera::new(self.eye, self.target, self.up, self.projection, width, height)
    }

    /// World-space ray (origin, unit direction) of pixel `(x, y)`, through its centre.
    pub fn ray(&self, x: usize, y: usize) -> ([f64; 3], [f64; 3]) {
        self.ray_at(self.screen_x(x), self.screen_y(y))
    }

    /// Column `x`'s pixel centre in [−1, 1], left to right.
    #[inline]
    pub(crate) fn screen_x(&self, x: usize) -> f64 {
        2.0 * (x as f64 + 0.5) / self.width as f64 - 1.0
    }

    /// Row `y`'s pixel centre in [−1, 1], top to bottom.
    #[inline]
    pub(crate) fn screen_y(&self, y: usize) -> f64 {
        1.0 - 2.0 * (y as f64 + 0.5) / self.height as f64
    }

    /// The ray through screen position (`sx`, `sy`) ([`Camera::screen_x`], [`Camera::screen_y`]).
    #[inline]
    pub(crate) fn ray_at(&self, sx: f64, sy: f64) -> ([f64; 3], [f64; 3]) {
        let aspect = self.aspect;
        match self.projection {
            Projection::Perspective { .. } => {
                let h = self.half_h;
                let (u, v) = (sx * h * aspect, sy * h);
                let d = [
                    self.forward[0] + u * self.right[0] + v * self.true_up[0],
                    self.forward[1] + u * self.right[1] + v * self.true_up[1],
                    self.forward[2] + u * self.right[2] + v * self.true_up[2],
                ];
                (self.eye, scale(d, 1.0 / norm(d)))
            }
            Projection::Orthographic { .. } => {
                let h = self.half_h;
                let (u, v) = (sx * h * aspect, sy * h);
                let o = [
                    self.eye[0] + u * self.right[0] + v * self.true_up[0],
                    self.eye[1] + u * self.right[1] + v * self.true_up[1],
                    self.eye[2] + u * self.right[2] + v * self.true_up[2],
                ];
                (o, self.forward)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_ray_and_row_order() {
        let cam =
            Camera::new([0.0, 0.0, 5.0], [0.0; 3], [0.0, 1.0, 0.0], Projection::Perspective { fov_y: 90.0 }, 3, 3)
                .unwrap();
        let (o, d) = cam.ray(1, 1);
        assert_eq!(o, [0.0, 0.0, 5.0]);
        assert!((d[2] + 1.0).abs() < 1e-15);
        // Row 0 is the top: its ray points up (+y).
        assert!(cam.ray(1, 0).1[1] > 0.0);
        assert!(cam.ray(1, 2).1[1] < 0.0);
        // Column 0 is on the left (−x when looking down −z with +y up).
        assert!(cam.ray(0, 1).1[0] < 0.0);
        // Pixel centres: at 90° the top row's centre is at v = 1 − 1/3.
        let d = cam.ray(1, 0).1;
        assert!((d[1] / -d[2] - 2.0 / 3.0).abs() < 1e-14);
    }

    #[test]
    fn orthographic_rays_are_parallel() {
        let cam =
            Camera::new([0.0, 0.0, 5.0], [0.0; 3], [0.0, 1.0, 0.0], Projection::Orthographic { height: 2.0 }, 4, 2)
                .unwrap();
        let (o0, d0) = cam.ray(0, 0);
        let (_, d1) = cam.ray(3, 1);
        assert_eq!(d0, d1);
        assert!((o0[0] + 1.5).abs() < 1e-14 && (o0[1] - 0.5).abs() < 1e-14);
    }

    #[test]
    fn bad_cameras() {
        let p = Projection::Perspective { fov_y: 45.0 };
        let e = Camera::new([1.0; 3], [1.0; 3], [0.0, 0.0, 1.0], p, 4, 4).unwrap_err();
        assert!(e.to_string().contains("camera.target"), "{e}");
        let e = Camera::new([0.0, 0.0, 1.0], [0.0; 3], [0.0, 0.0, 2.0], p, 4, 4).unwrap_err();
        assert!(e.to_string().contains("camera.up"), "{e}");
        let e = Camera::new([0.0, 0.0, 1.0], [0.0; 3], [0.0, 1.0, 0.0], p, 0, 4).unwrap_err();
        assert!(e.to_string().contains("width"), "{e}");
        let e = Camera::new([0.0, 0.0, 1.0], [0.0; 3], [0.0, 1.0, 0.0], Projection::Perspective { fov_y: 180.0 }, 4, 4)
            .unwrap_err();
        assert!(e.to_string().contains("fov_y"), "{e}");
    }

    #[test]
    fn orbit_frames_the_box() {
        let cam = Camera::orbit(([-1.0; 3], [1.0; 3]), 0.0, 0.0, Some(4.0), 45.0, 8, 8).unwrap();
        let r = 3f64.sqrt();
        assert!((cam.eye()[0] - 4.0 * r).abs() < 1e-12);
        assert_eq!(cam.target(), [0.0; 3]);
        let top = Camera::orbit(([-1.0; 3], [1.0; 3]), 30.0, 90.0, None, 45.0, 8, 8).unwrap();
        assert!(top.eye()[2] > 1.0);
    }
}

//! Ray–primitive intersection. Rays are `o + t·d` with unit `d`; hits report the ray
//! parameter and the unit outward normal. All tests are analytic except the height-field
//! mound, which is marched with a Lipschitz-safe step and refined by bisection.

use awmvs_core::{DMat3, DVec2, DVec3};

/// Hits closer than this (scene units along the ray) are ignored: self-intersection guard.
pub const T_MIN: f64 = 1e-7;

/// `sin x` by range reduction and an odd Taylor polynomial (|error| < 1e-7): the mound is
/// defined by this function, and libm's `sin` was most of the render time.
#[inline]
pub fn wave_sin(x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI, TAU};
    // Round to nearest by the 1.5·2⁵² trick (exact for |x| < 2⁵⁰): `f64::round` is a libm call.
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    let mut r = x - ((x * (1.0 / TAU) + MAGIC) - MAGIC) * TAU;
    if r > FRAC_PI_2 {
        r = PI - r;
    } else if r < -FRAC_PI_2 {
        r = -PI - r;
    }
    let r2 = r * r;
    r * (1.0
        + r2 * (-1.0 / 6.0
            + r2 * (1.0 / 120.0
                + r2 * (-1.0 / 5040.0 + r2 * (1.0 / 362_880.0 + r2 * (-1.0 / 39_916_800.0))))))
}

/// `(sin x, cos x)` from [`wave_sin`].
#[inline]
pub fn wave_sin_cos(x: f64) -> (f64, f64) {
    (wave_sin(x), wave_sin(x + std::f64::consts::FRAC_PI_2))
}

/// One sinusoidal bump layer of a mound: `amp · sin(k·q + phase)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wave {
    pub k: DVec2,
    pub amp: f64,
    pub phase: f64,
}

/// Geometric primitives. World frame is z up; the ground is z = 0.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    Sphere {
        center: DVec3,
        radius: f64,
    },
    /// An oriented box: `to_local` maps world offsets from `center` to box axes.
    Box {
        center: DVec3,
        half: DVec3,
        to_local: DMat3,
    },
    /// An upright cylinder standing on `base` (centre of its bottom cap).
    Cylinder {
        base: DVec3,
        radius: f64,
        height: f64,
    },
    /// A finite cylinder of any orientation (thin rods, posts): `to_local` is the rotation
    /// from world offsets (from `base`, the centre of one end cap) to a frame whose z is the
    /// axis, so in that frame it is the upright cylinder of `radius` and `length`.
    Rod {
        base: DVec3,
        to_local: DMat3,
        radius: f64,
        length: f64,
    },
    /// A bumpy height-field mound (the displaced surface).
    Mound(Mound),
    /// The ground disc z = 0, seen from above only.
    Ground {
        radius: f64,
    },
    /// The backdrop: an inward-facing cylinder around the z axis, one-sided so that its
    /// near half is invisible from outside and its far half closes the background.
    Wall {
        radius: f64,
        height: f64,
    },
}

/// A ray hit: parameter along the (unit) ray and unit outward normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    pub t: f64,
    pub normal: DVec3,
}

/// Roots of `a t² + 2 b t + c = 0` (note the halved linear term), ascending; numerically
/// stable form so that far cameras do not lose the near root to cancellation.
fn quadratic(a: f64, b: f64, c: f64) -> Option<(f64, f64)> {
    let disc = b * b - a * c;
    if disc < 0.0 || a == 0.0 {
        return None;
    }
    let q = -(b + b.signum() * disc.sqrt());
    if q == 0.0 {
        return Some((0.0, 0.0));
    }
    let (t0, t1) = (q / a, c / q);
    Some(if t0 <= t1 { (t0, t1) } else { (t1, t0) })
}

/// The rotation taking world offsets to a frame whose z axis is the unit `axis` (for
/// [`Shape::Rod`]).
pub fn frame_to_local(axis: DVec3) -> DMat3 {
    let z = axis.normalize();
    let helper = if z.z.abs() < 0.9 { DVec3::Z } else { DVec3::X };
    let x = helper.cross(z).normalize();
    let y = z.cross(x);
    // Rows x, y, z: local = R · world.
    DMat3::from_cols(x, y, z).transpose()
}

impl Shape {
    /// Whether anything of the shape lies on the ray before `t_max` (shadow rays).
    pub fn occludes(&self, o: DVec3, d: DVec3, t_max: f64) -> bool {
        match self {
            Shape::Mound(m) => m.occludes(o, d, t_max),
            other => other.intersect(o, d, t_max).is_some(),
        }
    }

    /// How far `p` is from the surface, exactly or as the residual of its implicit equation
    /// (vertical gap for the mound): 0 on the surface. For checks that GT points lie on it.
    pub fn surface_residual(&self, p: DVec3) -> f64 {
        match self {
            Shape::Sphere { center, radius } => ((p - *center).length() - radius).abs(),
            Shape::Box {
                center,
                half,
                to_local,
            } => {
                let q = (*to_local * (p - *center)).abs() - *half;
                (q.max(DVec3::ZERO).length() + q.max_element().min(0.0)).abs()
            }
            Shape::Cylinder {
                base,
                radius,
                height,
            } => {
                let l = p - *base;
                let q = DVec2::new(
                    DVec2::new(l.x, l.y).length() - radius,
                    (l.z - 0.5 * height).abs() - 0.5 * height,
                );
                (q.max(DVec2::ZERO).length() + q.max_element().min(0.0)).abs()
            }
            Shape::Rod {
                base,
                to_local,
                radius,
                length,
            } => Shape::Cylinder {
                base: DVec3::ZERO,
                radius: *radius,
                height: *length,
            }
            .surface_residual(*to_local * (p - *base)),
            Shape::Mound(m) => {
                if (DVec2::new(p.x, p.y) - m.center).length() < m.radius {
                    (p.z - m.height_at(DVec2::new(p.x, p.y))).abs()
                } else {
                    f64::INFINITY
                }
            }
            Shape::Ground { radius } => {
                if p.x * p.x + p.y * p.y <= radius * radius {
                    p.z.abs()
                } else {
                    f64::INFINITY
                }
            }
            Shape::Wall { radius, height } => {
                if (0.0..=*height).contains(&p.z) {
                    (DVec2::new(p.x, p.y).length() - radius).abs()
                } else {
                    f64::INFINITY
                }
            }
        }
    }

    /// Nearest hit with `T_MIN < t < t_max`.
    pub fn intersect(&self, o: DVec3, d: DVec3, t_max: f64) -> Option<Hit> {
        match self {
            Shape::Sphere { center, radius } => {
                let oc = o - *center;
                let (t0, t1) = quadratic(d.dot(d), oc.dot(d), oc.dot(oc) - radius * radius)?;
                let t = if t0 > T_MIN { t0 } else { t1 };
                (t > T_MIN && t < t_max).then(|| Hit {
                    t,
                    normal: (o + d * t - *center) / *radius,
                })
            }
            Shape::Box {
                center,
                half,
                to_local,
            } => {
                let lo = *to_local * (o - *center);
                let ld = *to_local * d;
                let (mut t_near, mut t_far) = (f64::NEG_INFINITY, f64::INFINITY);
                let mut axis = 0;
                for i in 0..3 {
                    if ld[i].abs() < 1e-300 {
                        if lo[i].abs() > half[i] {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / ld[i];
                    let (a, b) = ((-half[i] - lo[i]) * inv, (half[i] - lo[i]) * inv);
                    let (a, b) = if a <= b { (a, b) } else { (b, a) };
                    if a > t_near {
                        t_near = a;
                        axis = i;
                    }
                    t_far = t_far.min(b);
                }
                // Only entering hits: rays never start inside a box.
                if t_near > t_far || t_near <= T_MIN || t_near >= t_max {
                    return None;
                }
                let mut n = DVec3::ZERO;
                n[axis] = -ld[axis].signum();
                Some(Hit {
                    t: t_near,
                    normal: to_local.transpose() * n,
                })
            }
            Shape::Cylinder {
                base,
                radius,
                height,
            } => cylinder(o - *base, d, *radius, *height, t_max),
            Shape::Rod {
                base,
                to_local,
                radius,
                length,
            } => {
                // A rotation keeps the ray unit and its parameter t.
                let h = cylinder(
                    *to_local * (o - *base),
                    *to_local * d,
                    *radius,
                    *length,
                    t_max,
                )?;
                Some(Hit {
                    t: h.t,
                    normal: to_local.transpose() * h.normal,
                })
            }
            Shape::Mound(m) => m.intersect(o, d, t_max),
            Shape::Ground { radius } => {
                if d.z >= 0.0 || o.z <= 0.0 {
                    return None;
                }
                let t = -o.z / d.z;
                let p = o + d * t;
                (t > T_MIN && t < t_max && p.x * p.x + p.y * p.y <= radius * radius).then_some(
                    Hit {
                        t,
                        normal: DVec3::Z,
                    },
                )
            }
            Shape::Wall { radius, height } => {
                let (o2, d2) = (DVec2::new(o.x, o.y), DVec2::new(d.x, d.y));
                let (_, t) = quadratic(d2.dot(d2), o2.dot(d2), o2.dot(o2) - radius * radius)?;
                // The exit root is where the inward normal faces the ray.
                let p = o + d * t;
                (t > T_MIN && t < t_max && p.z >= 0.0 && p.z <= *height).then(|| Hit {
                    t,
                    normal: -DVec3::new(p.x, p.y, 0.0) / *radius,
                })
            }
        }
    }
}

/// Upright cylinder with its base at the origin (side and both caps).
fn cylinder(o: DVec3, d: DVec3, radius: f64, height: f64, t_max: f64) -> Option<Hit> {
    let mut best: Option<Hit> = None;
    let mut offer = |t: f64, normal: DVec3| {
        if t > T_MIN && t < t_max && best.is_none_or(|b| t < b.t) {
            best = Some(Hit { t, normal });
        }
    };
    let (o2, d2) = (DVec2::new(o.x, o.y), DVec2::new(d.x, d.y));
    if let Some((t0, _)) = quadratic(d2.dot(d2), o2.dot(d2), o2.dot(o2) - radius * radius) {
        let z = o.z + d.z * t0;
        if (0.0..=height).contains(&z) {
            let p = o + d * t0;
            offer(t0, DVec3::new(p.x, p.y, 0.0) / radius);
        }
    }
    if d.z.abs() > 1e-300 {
        for (zc, n) in [(height, DVec3::Z), (0.0, -DVec3::Z)] {
            // Caps are only hit from their outer side.
            if (o.z - zc) * n.z <= 0.0 {
                continue;
            }
            let t = (zc - o.z) / d.z;
            let p = o + d * t;
            if p.x * p.x + p.y * p.y <= radius * radius {
                offer(t, n);
            }
        }
    }
    best
}

/// A bumpy height field `z = h(x, y)` over a disc, rising smoothly from the ground:
/// `h = height · (1 − r²/R²)² · (1 + Σ waves)`, with `Σ |amp| < 1` so that `h ≥ 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct Mound {
    center: DVec2,
    radius: f64,
    height: f64,
    waves: Vec<Wave>,
    /// Upper bound of `|∇h|`, for the marching step.
    slope_bound: f64,
    /// Upper bound of `h`.
    top: f64,
    /// Upper bound of the spectral norm of the Hessian of `h`, for local step bounds.
    curvature_bound: f64,
}

impl Mound {
    /// A mound with its slope and height bounds computed from the waves.
    pub fn new(center: DVec2, radius: f64, height: f64, waves: Vec<Wave>) -> Self {
        let amp_sum: f64 = waves.iter().map(|w| w.amp.abs()).sum();
        let grad_sum: f64 = waves.iter().map(|w| w.amp.abs() * w.k.length()).sum();
        // max |∇w| of w = (1 − r²/R²)² is 8 / (3√3 R), reached at r = R/√3; max w = 1.
        let dw = 8.0 / (3.0 * 3f64.sqrt() * radius);
        // |∇²w| ≤ 12 / R² (w = (1 − s)², s = r²/R²); |∇²S| ≤ Σ |amp| |k|².
        let curv_sum: f64 = waves
            .iter()
            .map(|w| w.amp.abs() * w.k.length_squared())
            .sum();
        let ddw = 12.0 / (radius * radius);
        Self {
            center,
            radius,
            height,
            waves,
            // 1% margin: the polynomial sine's derivative is not exactly cos.
            slope_bound: 1.01 * height * (dw * (1.0 + amp_sum) + grad_sum),
            top: height * (1.0 + amp_sum),
            curvature_bound: 1.01
                * height
                * (ddw * (1.0 + amp_sum) + 2.0 * dw * grad_sum + curv_sum),
        }
    }

    /// Upper bound of the gradient magnitude.
    pub fn slope_bound(&self) -> f64 {
        self.slope_bound
    }

    /// Height at world `(x, y)`; 0 outside the disc.
    pub fn height_at(&self, xy: DVec2) -> f64 {
        let q = xy - self.center;
        let r2 = q.length_squared() / (self.radius * self.radius);
        if r2 >= 1.0 {
            return 0.0;
        }
        let s: f64 = 1.0
            + self
                .waves
                .iter()
                .map(|w| w.amp * wave_sin(w.k.dot(q) + w.phase))
                .sum::<f64>();
        self.height * (1.0 - r2) * (1.0 - r2) * s
    }

    /// Height and its gradient at world `(x, y)`; zeros outside the disc.
    pub fn height_and_gradient(&self, xy: DVec2) -> (f64, DVec2) {
        let q = xy - self.center;
        let rr = self.radius * self.radius;
        let r2 = q.length_squared() / rr;
        if r2 >= 1.0 {
            return (0.0, DVec2::ZERO);
        }
        let w = (1.0 - r2) * (1.0 - r2);
        let dw = q * (-4.0 * (1.0 - r2) / rr);
        let (mut s, mut ds) = (1.0, DVec2::ZERO);
        for wave in &self.waves {
            let (sin, cos) = wave_sin_cos(wave.k.dot(q) + wave.phase);
            s += wave.amp * sin;
            ds += wave.k * (wave.amp * cos);
        }
        (self.height * w * s, (dw * s + ds * w) * self.height)
    }

    /// The ray's parameter interval inside the bounding cylinder `r < R`, `0 ≤ z ≤ top`.
    fn clip(&self, o: DVec3, d: DVec3, t_max: f64) -> Option<(f64, f64)> {
        let (mut t0, mut t1) = (T_MIN, t_max);
        let (o2, d2) = (DVec2::new(o.x, o.y) - self.center, DVec2::new(d.x, d.y));
        let c = o2.length_squared() - self.radius * self.radius;
        if d2.length_squared() > 1e-24 {
            let (a, b) = quadratic(d2.length_squared(), o2.dot(d2), c)?;
            t0 = t0.max(a);
            t1 = t1.min(b);
        } else if c >= 0.0 {
            return None;
        }
        if d.z.abs() > 1e-300 {
            let (a, b) = ((0.0 - o.z) / d.z, (self.top - o.z) / d.z);
            let (a, b) = if a <= b { (a, b) } else { (b, a) };
            t0 = t0.max(a);
            t1 = t1.min(b);
        } else if o.z < 0.0 || o.z > self.top {
            return None;
        }
        (t0 < t1).then_some((t0, t1))
    }

    /// First crossing of the unit ray below the height field.
    ///
    /// Conservative marching: over a step `s` the gap `z − h` shrinks by at most
    /// `s·(|d_z| + |∇h(p)|·|d_xy|) + s²·H·|d_xy|` (H bounds the Hessian), and by at most
    /// `s·(|d_z| + G·|d_xy|)` (G bounds the slope); the larger of the two steps that keep the
    /// gap positive is taken, so no crossing is jumped over. The local bound makes the
    /// approach converge fast on smooth parts. A floor on the step bounds the work for grazing
    /// rays (it can skip slivers thinner than `2e-4·R`); the crossing is then refined.
    pub fn intersect(&self, o: DVec3, d: DVec3, t_max: f64) -> Option<Hit> {
        let gap = |t: f64| {
            let p = o + d * t;
            p.z - self.height_at(DVec2::new(p.x, p.y))
        };
        let (a, b) = self.march(o, d, t_max, 2e-4 * self.radius)?;
        self.refine(o, d, a, b, &gap)
    }

    /// Whether the ray crosses the surface before `t_max` (shadow rays: a coarser step floor,
    /// no refinement; shadows only need to be the same from every view, not exact).
    pub fn occludes(&self, o: DVec3, d: DVec3, t_max: f64) -> bool {
        self.march(o, d, t_max, 2e-3 * self.radius).is_some()
    }

    /// Marches to the first bracket `(t, gap ≥ 0), (t', gap < 0)` of a crossing.
    fn march(
        &self,
        o: DVec3,
        d: DVec3,
        t_max: f64,
        min_step: f64,
    ) -> Option<((f64, f64), (f64, f64))> {
        let (t0, t1) = self.clip(o, d, t_max)?;
        let dxy = DVec2::new(d.x, d.y).length();
        let dz = d.z.abs();
        let global_rate = dz + self.slope_bound * dxy;
        let hd = self.curvature_bound * dxy;
        let eval = |t: f64| {
            let p = o + d * t;
            let (h, grad) = self.height_and_gradient(DVec2::new(p.x, p.y));
            (p.z - h, grad)
        };
        let (mut t, (mut g, mut grad)) = (t0, eval(t0));
        if g < 0.0 {
            // Starts below the surface: only a ray leaving it, which sees its back.
            return None;
        }
        for _ in 0..4096 {
            let b = dz + grad.length() * dxy;
            // Largest s with hd·s² + b·s ≤ g (stable root form).
            let local = 2.0 * g / (b + (b * b + 4.0 * hd * g).sqrt());
            let safe = local.max(g / global_rate).max(min_step);
            let tn = (t + safe).min(t1);
            let (gn, gradn) = eval(tn);
            if gn < 0.0 {
                return Some(((t, g), (tn, gn)));
            }
            if tn >= t1 {
                return None;
            }
            (t, g, grad) = (tn, gn, gradn);
        }
        None
    }

    /// Illinois (modified regula falsi) on a bracket `ga ≥ 0 > gb`.
    fn refine(
        &self,
        o: DVec3,
        d: DVec3,
        (mut a, mut ga): (f64, f64),
        (mut b, mut gb): (f64, f64),
        gap: &dyn Fn(f64) -> f64,
    ) -> Option<Hit> {
        let mut side = 0;
        for _ in 0..100 {
            if b - a <= 1e-13 * b.abs().max(1.0) {
                break;
            }
            let mut m = (a * gb - b * ga) / (gb - ga);
            if !(m > a && m < b) {
                m = 0.5 * (a + b);
            }
            let gm = gap(m);
            if gm == 0.0 {
                (a, b) = (m, m);
                break;
            }
            if gm < 0.0 {
                (b, gb) = (m, gm);
                if side == -1 {
                    ga *= 0.5;
                }
                side = -1;
            } else {
                (a, ga) = (m, gm);
                if side == 1 {
                    gb *= 0.5;
                }
                side = 1;
            }
        }
        let t = 0.5 * (a + b);
        if t <= T_MIN {
            return None;
        }
        let p = o + d * t;
        let (_, grad) = self.height_and_gradient(DVec2::new(p.x, p.y));
        Some(Hit {
            t,
            normal: DVec3::new(-grad.x, -grad.y, 1.0).normalize(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn approx(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn sphere_box_cylinder_analytic_hits() {
        let o = DVec3::new(0.0, 0.0, 10.0);
        let d = -DVec3::Z;
        let s = Shape::Sphere {
            center: DVec3::new(0.0, 0.0, 1.0),
            radius: 0.5,
        };
        let h = s.intersect(o, d, 100.0).unwrap();
        assert!(approx(h.t, 8.5, 1e-12) && approx(h.normal.z, 1.0, 1e-12));
        assert!(s.intersect(o, d, 8.0).is_none());
        let b = Shape::Box {
            center: DVec3::new(0.0, 0.0, 1.0),
            half: DVec3::new(0.5, 0.5, 0.25),
            to_local: DMat3::from_rotation_z(0.3),
        };
        let h = b.intersect(o, d, 100.0).unwrap();
        assert!(approx(h.t, 8.75, 1e-12) && approx(h.normal.z, 1.0, 1e-12));
        let side = b
            .intersect(DVec3::new(-5.0, 0.0, 1.0), DVec3::X, 100.0)
            .unwrap();
        assert!(side.normal.x < -0.9);
        let c = Shape::Cylinder {
            base: DVec3::ZERO,
            radius: 1.0,
            height: 2.0,
        };
        let h = c.intersect(o, d, 100.0).unwrap();
        assert!(approx(h.t, 8.0, 1e-12) && h.normal == DVec3::Z);
        let h = c
            .intersect(DVec3::new(-5.0, 0.0, 1.0), DVec3::X, 100.0)
            .unwrap();
        assert!(approx(h.t, 4.0, 1e-12) && approx(h.normal.x, -1.0, 1e-12));
    }

    #[test]
    fn tilted_rod_hits_match_the_infinite_cylinder() {
        let axis = DVec3::new(0.3, -0.2, 1.0).normalize();
        let base = DVec3::new(0.5, 0.2, 0.0);
        let radius = 0.02;
        let rod = Shape::Rod {
            base,
            to_local: frame_to_local(axis),
            radius,
            length: 2.0,
        };
        let o = DVec3::new(-4.0, 0.7, 1.2);
        for k in 0..50 {
            // Aim at points on the axis, offset sideways by less than the radius.
            let a = base + axis * (0.2 + 0.03 * k as f64);
            let side = axis.cross(DVec3::Z).normalize() * (radius * (k as f64 / 50.0 - 0.5));
            let d = (a + side - o).normalize();
            let h = rod.intersect(o, d, 100.0).unwrap();
            // Infinite cylinder: |(o + t d − base) × axis| = radius, nearer root.
            let (w, dd) = ((o - base).cross(axis), d.cross(axis));
            let (qa, qb, qc) = (dd.dot(dd), w.dot(dd), w.dot(w) - radius * radius);
            let t = (-qb - (qb * qb - qa * qc).sqrt()) / qa;
            assert!(approx(h.t, t, 1e-9 * t), "{} vs {t}", h.t);
            assert!(rod.surface_residual(o + d * h.t) < 1e-9);
            assert!(h.normal.dot(axis).abs() < 1e-9 && h.normal.dot(d) < 0.0);
        }
        assert!(rod.intersect(o, DVec3::Z, 100.0).is_none());
    }

    #[test]
    fn wave_sine_matches_libm() {
        for i in -20000..20000 {
            let x = i as f64 * 0.00731;
            let (s, c) = wave_sin_cos(x);
            assert!(
                (s - x.sin()).abs() < 2e-7 && (c - x.cos()).abs() < 2e-7,
                "{x}"
            );
        }
    }

    #[test]
    fn wall_is_one_sided() {
        let w = Shape::Wall {
            radius: 3.0,
            height: 4.0,
        };
        // From outside, through the near side, onto the far side.
        let h = w
            .intersect(DVec3::new(-5.0, 0.0, 1.0), DVec3::X, 100.0)
            .unwrap();
        assert!(approx(h.t, 8.0, 1e-12) && approx(h.normal.x, -1.0, 1e-12));
        // Over the top: a hole.
        let d = DVec3::new(1.0, 0.0, 1.0).normalize();
        assert!(w.intersect(DVec3::new(-5.0, 0.0, 1.0), d, 100.0).is_none());
        let g = Shape::Ground { radius: 5.0 };
        assert!(
            g.intersect(DVec3::new(0.0, 0.0, -1.0), DVec3::Z, 10.0)
                .is_none()
        );
        assert!(approx(
            g.intersect(DVec3::new(0.0, 0.0, 2.0), -DVec3::Z, 10.0)
                .unwrap()
                .t,
            2.0,
            0.0
        ));
    }

    fn test_mound() -> Mound {
        let waves = vec![
            Wave {
                k: DVec2::new(9.0, 2.0),
                amp: 0.3,
                phase: 0.4,
            },
            Wave {
                k: DVec2::new(-3.0, 7.0),
                amp: 0.25,
                phase: 1.1,
            },
        ];
        Mound::new(DVec2::new(0.2, -0.1), 1.0, 0.5, waves)
    }

    #[test]
    fn mound_hits_lie_on_the_height_field_and_are_first() {
        let m = test_mound();
        let mut hits = 0;
        for i in 0..400 {
            let a = i as f64 * 0.05;
            let o = DVec3::new(3.0 * a.cos(), 3.0 * a.sin(), 1.5 + 0.5 * (a * 0.3).sin());
            let target = DVec3::new(
                0.2 + 0.6 * (a * 1.7).sin(),
                -0.1 + 0.6 * (a * 2.3).cos(),
                0.0,
            );
            let d = (target - o).normalize();
            let Some(h) = m.intersect(o, d, 100.0) else {
                continue;
            };
            hits += 1;
            let p = o + d * h.t;
            let z = m.height_at(DVec2::new(p.x, p.y));
            assert!((p.z - z).abs() < 1e-9, "{} vs {z}", p.z);
            // Dense brute-force scan: no earlier crossing.
            for k in 0..2000 {
                let t = h.t * k as f64 / 2000.0;
                let q = o + d * t;
                assert!(
                    q.z >= m.height_at(DVec2::new(q.x, q.y)) - 1e-9,
                    "earlier crossing at {t} < {}",
                    h.t
                );
            }
        }
        assert!(hits > 350, "{hits}");
    }

    #[test]
    fn mound_slope_bound_holds() {
        let m = test_mound();
        for i in 0..5041 {
            let q = DVec2::new(
                (i % 71) as f64 / 71.0 * 2.2 - 0.9,
                (i / 71) as f64 / 71.0 * 2.2 - 1.2,
            );
            let (_, g) = m.height_and_gradient(q);
            assert!(
                g.length() <= m.slope_bound(),
                "{} > {}",
                g.length(),
                m.slope_bound()
            );
            // Curvature bound: the gradient changes no faster than it allows.
            let (_, g2) = m.height_and_gradient(q + DVec2::new(1e-4, -2e-4));
            assert!((g2 - g).length() <= m.curvature_bound * 1e-4 * 5f64.sqrt() * (1.0 + 1e-6));
            // The analytic gradient matches finite differences.
            let e = 1e-6;
            let fd = DVec2::new(
                m.height_at(q + DVec2::X * e) - m.height_at(q - DVec2::X * e),
                m.height_at(q + DVec2::Y * e) - m.height_at(q - DVec2::Y * e),
            ) / (2.0 * e);
            assert!((fd - g).length() < 1e-5, "{fd} vs {g}");
        }
    }
}

//! Stimulus shapes and the two queries the sensor model needs: how deep a cell point lies inside
//! a shape (force), and how far the shape is along the cell's normal ray (proximity).

use nalgebra::Vector3;

/// A stimulus shape, placed in the base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// Sphere of `radius` about `centre`.
    Sphere { centre: Vector3<f64>, radius: f64 },
    /// Capsule: the points within `radius` of the segment `centre +- s axis`, |s| <= half_length
    /// (`axis` a unit vector).
    Capsule { centre: Vector3<f64>, axis: Vector3<f64>, half_length: f64, radius: f64 },
}

/// Where a point lies relative to a shape's surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Penetration {
    /// Depth below the surface [m] (> 0 inside).
    pub depth: f64,
    /// Outward surface normal of the shape at the closest point (unit).
    pub normal: Vector3<f64>,
    /// Closest point of the shape's core (centre or segment point).
    pub core: Vector3<f64>,
}

impl Shape {
    /// The closest point of the shape's core (sphere centre, capsule segment) to `p`, and radius.
    #[inline]
    fn core_point(&self, p: &Vector3<f64>) -> (Vector3<f64>, f64) {
        match *self {
            Shape::Sphere { centre, radius } => (centre, radius),
            Shape::Capsule { centre, axis, half_length, radius } => {
                let s = (p - centre).dot(&axis).clamp(-half_length, half_length);
                (centre + axis * s, radius)
            }
        }
    }

    /// Penetration of point `p`, or `None` when `p` is outside.
    #[inline]
    pub fn penetration(&self, p: &Vector3<f64>) -> Option<Penetration> {
        let (core, r) = self.core_point(p);
        let v = p - core;
        let dist = v.norm();
        if dist >= r {
            return None;
        }
        let normal = if dist > 1e-12 { v / dist } else { Vector3::z() };
        Some(Penetration { depth: r - dist, normal, core })
    }

    /// Euclidean distance from `p` to the surface (negative inside).
    pub fn surface_distance(&self, p: &Vector3<f64>) -> f64 {
        let (core, r) = self.core_point(p);
        (p - core).norm() - r
    }

    /// Distance along the ray `origin + t dir` (t >= 0, `dir` unit) to the surface; 0 when the
    /// origin is inside, `None` when the ray misses.
    #[inline]
    pub fn ray_distance(&self, origin: &Vector3<f64>, dir: &Vector3<f64>) -> Option<f64> {
        match *self {
            Shape::Sphere { centre, radius } => ray_sphere(origin, dir, &centre, radius),
            Shape::Capsule { centre, axis, half_length, radius } => {
                if self.surface_distance(origin) <= 0.0 {
                    return Some(0.0);
                }
                let mut best: Option<f64> = None;
                let mut take = |t: Option<f64>| {
                    if let Some(t) = t {
                        best = Some(best.map_or(t, |b: f64| b.min(t)));
                    }
                };
                // Lateral surface of the cylinder |(x - c) x axis| = r, axial part within the segment.
                let m = origin - centre;
                let n_perp = dir - axis * dir.dot(&axis);
                let m_perp = m - axis * m.dot(&axis);
                let a = n_perp.dot(&n_perp);
                if a > 1e-12 {
                    let b = m_perp.dot(&n_perp);
                    let c = m_perp.dot(&m_perp) - radius * radius;
                    let disc = b * b - a * c;
                    if disc >= 0.0 {
                        let t = (-b - disc.sqrt()) / a;
                        let s = (m + dir * t).dot(&axis);
                        if t >= 0.0 && s.abs() <= half_length {
                            take(Some(t));
                        }
                    }
                }
                take(ray_sphere(origin, dir, &(centre + axis * half_length), radius));
                take(ray_sphere(origin, dir, &(centre - axis * half_length), radius));
                best
            }
        }
    }
}

/// Ray from `origin` along unit `dir` against a sphere: first hit t >= 0; 0 inside; None on a miss.
#[inline]
pub fn ray_sphere(origin: &Vector3<f64>, dir: &Vector3<f64>, centre: &Vector3<f64>, radius: f64) -> Option<f64> {
    let m = origin - centre;
    let c = m.dot(&m) - radius * radius;
    if c <= 0.0 {
        return Some(0.0);
    }
    let b = m.dot(dir);
    if b > 0.0 {
        // Outside and pointing away.
        return None;
    }
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    Some(-b - disc.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_queries() {
        let s = Shape::Sphere { centre: Vector3::new(0.0, 0.0, 1.0), radius: 0.5 };
        let d = s.ray_distance(&Vector3::zeros(), &Vector3::z()).unwrap();
        assert!((d - 0.5).abs() < 1e-12);
        assert_eq!(s.ray_distance(&Vector3::zeros(), &-Vector3::z()), None);
        assert_eq!(s.ray_distance(&Vector3::zeros(), &Vector3::x()), None);
        let p = s.penetration(&Vector3::new(0.0, 0.0, 0.6)).unwrap();
        assert!((p.depth - 0.1).abs() < 1e-12);
        assert!((p.normal - -Vector3::z()).norm() < 1e-12);
        assert!(s.penetration(&Vector3::zeros()).is_none());
    }

    #[test]
    fn capsule_queries() {
        let c =
            Shape::Capsule { centre: Vector3::new(0.0, 0.0, 1.0), axis: Vector3::x(), half_length: 0.5, radius: 0.2 };
        // Lateral hit from below.
        let d = c.ray_distance(&Vector3::new(0.3, 0.0, 0.0), &Vector3::z()).unwrap();
        assert!((d - 0.8).abs() < 1e-12);
        // End-cap hit along the axis.
        let d = c.ray_distance(&Vector3::new(-2.0, 0.0, 1.0), &Vector3::x()).unwrap();
        assert!((d - 1.3).abs() < 1e-12);
        // Beyond the end cap, looking up: miss.
        assert_eq!(c.ray_distance(&Vector3::new(1.0, 0.0, 0.0), &Vector3::z()), None);
        let p = c.penetration(&Vector3::new(0.4, 0.0, 0.85)).unwrap();
        assert!((p.depth - 0.05).abs() < 1e-12);
        assert_eq!(c.ray_distance(&Vector3::new(0.4, 0.0, 0.85), &Vector3::z()), Some(0.0));
    }
}

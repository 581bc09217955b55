//! Whether the robot, swept along a straight motion, comes within its margin of one voxel:
//! decided by closed-form distances where the shapes make that cheap, and left to parry only
//! when the distance lies within rounding of the margin. parry's shape cast runs an iterative
//! GJK per voxel; the closed forms below cost a few dozen flops, and the checks of a detour's
//! smoothing, its goal links and a big robot's obstacle report are mostly such decisions
//! (`benches/detour.rs`).

use crate::collision::box_entry;
use crate::robot::{Robot, RobotShape};

/// How close to the margin, metres, a closed-form distance leaves the decision to parry: far
/// above both its f64 GJK tolerance and the rounding of the closed forms.
const UNDECIDED_BAND_M: f64 = 1e-4;

/// What the closed form says of the robot swept against one voxel.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub(crate) enum Contact {
    /// It comes within the margin: parry's sweep would find a contact.
    Hit,
    /// It stays farther than the margin: parry's sweep would find none.
    Miss,
    /// Too close to tell, or a motion the closed forms do not cover: ask parry.
    Unsure,
}

/// The robot starting at the origin and moving by `motion_m` against the voxel cube of half
/// edge `half_voxel_m` centred at `voxel_m` (relative to the start), kept `margin_m` away.
pub(crate) fn contact(
    robot: &Robot,
    motion_m: [f64; 3],
    voxel_m: [f64; 3],
    half_voxel_m: f64,
    margin_m: f64,
) -> Contact {
    match robot.shape() {
        RobotShape::Capsule { radius_m, height_m } => {
            // An upright capsule swept horizontally is a vertical segment swept along a
            // horizontal one, grown by the radius: its distance to the voxel splits into the
            // horizontal distance from the motion to the voxel's square and the vertical gap.
            if motion_m[2] != 0.0 {
                return Contact::Unsure;
            }
            let half_axis = (height_m / 2.0 - radius_m).max(0.0);
            let across = segment_square_distance(
                [motion_m[0], motion_m[1]],
                [voxel_m[0], voxel_m[1]],
                half_voxel_m,
            );
            let vertical = (voxel_m[2].abs() - half_voxel_m - half_axis).max(0.0);
            let gap = (across * across + vertical * vertical).sqrt();
            decide(gap, radius_m + margin_m)
        }
        RobotShape::Cuboid { half_extents_m } => {
            // A box swept by a motion meets the voxel where the motion meets the voxel grown by
            // the box: inside it when it meets the grown box shrunk by the band, farther than
            // the margin when it misses the grown box grown by the margin and the band.
            let band = UNDECIDED_BAND_M;
            let inner = half_extents_m.map(|h| h + half_voxel_m - band);
            if inner.iter().all(|h| *h > 0.0) && box_entry(voxel_m, motion_m, inner).is_some() {
                return Contact::Hit;
            }
            let outer = half_extents_m.map(|h| h + half_voxel_m + margin_m + band);
            if box_entry(voxel_m, motion_m, outer).is_none() {
                return Contact::Miss;
            }
            Contact::Unsure
        }
    }
}

/// A lower bound of the fraction of `motion_m` at which the robot, starting at the origin,
/// first comes within `margin_m` of the box of half sizes `half_m` centred at `centre_m` (a
/// voxel, or the part of a chunk that holds voxels), tighter than its bounding box's for an
/// upright capsule moving horizontally: `None` if it clearly never does, `Some(0.0)` if it may
/// from the start. For a voxel, `None` is also [`Contact::Miss`]; the bound is never later
/// than parry's.
pub(crate) fn first_contact_bound(
    robot: &Robot,
    motion_m: [f64; 3],
    centre_m: [f64; 3],
    half_m: [f64; 3],
    margin_m: f64,
) -> Option<f64> {
    let RobotShape::Capsule { radius_m, height_m } = robot.shape() else {
        return Some(0.0);
    };
    if motion_m[2] != 0.0 {
        return Some(0.0);
    }
    // The vertical gap stays as it is: the horizontal distance must come within what the
    // radius (grown by the margin and the band, so the bound is early) leaves of it.
    let half_axis = (height_m / 2.0 - radius_m).max(0.0);
    let vertical = (centre_m[2].abs() - half_m[2] - half_axis).max(0.0);
    let reach = radius_m + margin_m;
    let grown = reach + UNDECIDED_BAND_M.max(1e-6 * reach);
    if vertical >= grown {
        return None;
    }
    let within = (grown * grown - vertical * vertical).sqrt();
    rounded_rectangle_entry(
        [motion_m[0], motion_m[1]],
        [centre_m[0], centre_m[1]],
        [half_m[0], half_m[1]],
        within,
    )
}

/// The first fraction in `[0, 1]` at which the point moving from the origin by `motion` comes
/// within `within` of the rectangle centred at `centre` with half sizes `half`, if it does:
/// the first entry into the rectangle grown along x, along y, or into one of its corners'
/// discs.
fn rounded_rectangle_entry(
    motion: [f64; 2],
    centre: [f64; 2],
    half: [f64; 2],
    within: f64,
) -> Option<f64> {
    let slabs = [[half[0] + within, half[1]], [half[0], half[1] + within]]
        .into_iter()
        .filter_map(|grown| slab_entry(motion, centre, grown));
    let discs = [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)]
        .into_iter()
        .filter_map(|(sx, sy)| {
            let corner = [centre[0] + sx * half[0], centre[1] + sy * half[1]];
            disc_entry(motion, corner, within)
        });
    slabs.chain(discs).min_by(f64::total_cmp)
}

/// The first fraction in `[0, 1]` at which the moving point is in the closed rectangle of half
/// sizes `half` around `centre`.
fn slab_entry(motion: [f64; 2], centre: [f64; 2], half: [f64; 2]) -> Option<f64> {
    let (mut enter, mut leave) = (0.0_f64, 1.0_f64);
    for axis in 0..2 {
        let (c, m, h) = (centre[axis], motion[axis], half[axis]);
        if m == 0.0 {
            if c.abs() > h {
                return None;
            }
            continue;
        }
        let (mut a, mut b) = ((c - h) / m, (c + h) / m);
        if a > b {
            std::mem::swap(&mut a, &mut b);
        }
        enter = enter.max(a);
        leave = leave.min(b);
        if enter > leave {
            return None;
        }
    }
    Some(enter)
}

/// The first fraction in `[0, 1]` at which the moving point is within `radius` of `centre`.
fn disc_entry(motion: [f64; 2], centre: [f64; 2], radius: f64) -> Option<f64> {
    let (cx, cy) = (centre[0], centre[1]);
    let c = cx * cx + cy * cy - radius * radius;
    if c <= 0.0 {
        return Some(0.0);
    }
    let a = motion[0] * motion[0] + motion[1] * motion[1];
    let b = motion[0] * cx + motion[1] * cy;
    // |t m - centre|^2 = radius^2: a t^2 - 2 b t + c = 0, the first root.
    let discriminant = b * b - a * c;
    if a == 0.0 || discriminant < 0.0 || b <= 0.0 {
        return None;
    }
    let t = c / (b + discriminant.sqrt());
    (t <= 1.0).then_some(t)
}

/// [`Contact::Hit`] if `gap_m` is clearly within `reach_m`, [`Contact::Miss`] if clearly
/// beyond it.
fn decide(gap_m: f64, reach_m: f64) -> Contact {
    let band = UNDECIDED_BAND_M.max(1e-6 * reach_m);
    if gap_m < reach_m - band {
        Contact::Hit
    } else if gap_m > reach_m + band {
        Contact::Miss
    } else {
        Contact::Unsure
    }
}

/// The distance between the segment from the origin to `motion` and the square centred at
/// `centre` with half edge `half`, in the plane. Zero if they meet; otherwise attained at an
/// end of the segment or a corner of the square, as between any two disjoint convex polygons.
fn segment_square_distance(motion: [f64; 2], centre: [f64; 2], half: f64) -> f64 {
    if segment_meets_square(motion, centre, half) {
        return 0.0;
    }
    let to_square = |p: [f64; 2]| {
        let dx = ((p[0] - centre[0]).abs() - half).max(0.0);
        let dy = ((p[1] - centre[1]).abs() - half).max(0.0);
        (dx * dx + dy * dy).sqrt()
    };
    let length_sq = motion[0] * motion[0] + motion[1] * motion[1];
    let to_segment = |q: [f64; 2]| {
        let t = if length_sq > 0.0 {
            ((q[0] * motion[0] + q[1] * motion[1]) / length_sq).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (dx, dy) = (q[0] - t * motion[0], q[1] - t * motion[1]);
        (dx * dx + dy * dy).sqrt()
    };
    let mut nearest = to_square([0.0, 0.0]).min(to_square(motion));
    for (sx, sy) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
        nearest = nearest.min(to_segment([centre[0] + sx * half, centre[1] + sy * half]));
    }
    nearest
}

/// Whether the segment from the origin to `motion` meets the closed square (slab test).
fn segment_meets_square(motion: [f64; 2], centre: [f64; 2], half: f64) -> bool {
    let (mut enter, mut leave) = (0.0_f64, 1.0_f64);
    for axis in 0..2 {
        let (c, m) = (centre[axis], motion[axis]);
        if m == 0.0 {
            if c.abs() > half {
                return false;
            }
            continue;
        }
        let (mut a, mut b) = ((c - half) / m, (c + half) / m);
        if a > b {
            std::mem::swap(&mut a, &mut b);
        }
        enter = enter.max(a);
        leave = leave.min(b);
        if enter > leave {
            return false;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn robot(capsule: bool, size: (f64, f64, f64), margin_m: f64) -> Robot {
        let robot = if capsule {
            Robot::capsule(size.0, 2.0 * size.0 + size.1)
        } else {
            Robot::cuboid([size.0, size.1, size.2])
        };
        robot
            .and_then(|r| r.with_margin_m(margin_m))
            .expect("a robot")
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        /// The closed forms never contradict parry: wherever they decide, parry's sweep agrees.
        #[test]
        fn the_closed_forms_agree_with_parry_wherever_they_decide(
            capsule in any::<bool>(),
            size in (0.05..1.5_f64, 0.05..1.5_f64, 0.05..1.5_f64),
            margin in prop_oneof![Just(0.0), 0.0..0.3_f64],
            motion in (-3.0..3.0_f64, -3.0..3.0_f64, prop_oneof![Just(0.0), -1.0..1.0_f64]),
            voxel in (-3.0..3.0_f64, -3.0..3.0_f64, -2.0..2.0_f64),
            half in prop_oneof![Just(0.1), 0.05..0.3_f64],
            still in any::<bool>(),
        ) {
            let robot = robot(capsule, size, margin);
            let motion = if still { [0.0; 3] } else { [motion.0, motion.1, motion.2] };
            let voxel = [voxel.0, voxel.1, voxel.2];
            let decided = contact(&robot, motion, voxel, half, margin);
            let parry = robot.parry().sweep(motion, voxel, half, margin).is_some();
            match decided {
                Contact::Hit => prop_assert!(parry, "{decided:?} {motion:?} {voxel:?}"),
                Contact::Miss => prop_assert!(!parry, "{decided:?} {motion:?} {voxel:?}"),
                Contact::Unsure => {}
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        /// The bound never comes after parry's first contact, and says never only where parry
        /// finds none; a box around the voxel is bounded no later.
        #[test]
        fn the_contact_bound_is_never_later_than_parry(
            size in (0.05..1.5_f64, 0.05..1.5_f64),
            margin in prop_oneof![Just(0.0), 0.0..0.3_f64],
            motion in (-3.0..3.0_f64, -3.0..3.0_f64),
            voxel in (-3.0..3.0_f64, -3.0..3.0_f64, -2.0..2.0_f64),
            half in prop_oneof![Just(0.1), 0.05..0.3_f64],
            still in any::<bool>(),
            grow in [0.0..1.0_f64, 0.0..1.0_f64, 0.0..1.0_f64],
        ) {
            let robot = robot(true, (size.0, size.1, 0.0), margin);
            let motion = if still { [0.0; 3] } else { [motion.0, motion.1, 0.0] };
            let voxel = [voxel.0, voxel.1, voxel.2];
            let bound = first_contact_bound(&robot, motion, voxel, [half; 3], margin);
            let parry = robot.parry().sweep(motion, voxel, half, margin);
            // A box holding the voxel (a chunk's part) is met no later than the voxel.
            let around = [0, 1, 2].map(|a| voxel[a] + grow[a] * [0.3, -0.7, 0.5][a]);
            let box_half = [0, 1, 2].map(|a| half + grow[a]);
            let box_bound = first_contact_bound(&robot, motion, around, box_half, margin);
            if let Some(voxel_bound) = bound {
                prop_assert!(box_bound.is_some_and(|b| b <= voxel_bound), "{box_bound:?}");
            }
            match (bound, parry) {
                (None, Some(hit)) => prop_assert!(false, "never, but parry at {}", hit.fraction),
                (Some(bound), Some(hit)) => {
                    prop_assert!(bound <= hit.fraction, "{bound} after {}", hit.fraction);
                }
                (_, None) => {}
            }
        }
    }

    #[test]
    fn a_capsule_passing_a_voxel_is_decided_without_parry() {
        let robot = robot(true, (0.3, 0.6, 0.0), 0.0);
        // Moving 2 m along x, the voxel 0.5 m to the side (0.4 m to its face): a miss.
        let miss = contact(&robot, [2.0, 0.0, 0.0], [1.0, 0.5, 0.0], 0.1, 0.0);
        assert_eq!(miss, Contact::Miss);
        // 0.3 m to the side: its face at 0.2 m, within the radius.
        let hit = contact(&robot, [2.0, 0.0, 0.0], [1.0, 0.3, 0.0], 0.1, 0.0);
        assert_eq!(hit, Contact::Hit);
        // A rising motion is parry's.
        let rising = contact(&robot, [2.0, 0.0, 0.5], [1.0, 0.5, 0.0], 0.1, 0.0);
        assert_eq!(rising, Contact::Unsure);
    }
}

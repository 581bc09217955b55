//! Timings on the scale: a 0.2 m grid in a 40 m window. Run with
//! `cargo test --release -p spade-geometry -- --ignored --nocapture timing`.

use std::time::Instant;

use spade_geometry::{Robot, SearchOptions};

use crate::support::{map, planar, wall};

#[test]
#[ignore = "a timing, not a test: run it in release"]
fn timing_of_a_check_and_a_detour_on_a_40_m_window() -> Result<(), Box<dyn std::error::Error>> {
    let mut map = map(0.2, 20.0, [0.0, 0.0, 1.0]);
    // A street-wide wall with a gap 6 m off the route, and 100,000 voxels of clutter elsewhere.
    wall(&mut map, 0.0, Some((6.0, 7.4)));
    map.insert_box([8.0, -18.0, 0.0], [18.0, -8.0, 8.0])?;
    let robot = Robot::capsule(0.3, 1.2)?;
    let (from, to) = ([-15.0, 0.0, 1.0], [15.0, 0.0, 1.0]);
    println!("map: {} voxels", map.len());

    let runs = 100;
    let started = Instant::now();
    let mut check = map.check_route(&robot, &[from, to])?;
    for _ in 1..runs {
        check = map.check_route(&robot, &[from, to])?;
    }
    println!(
        "check of a 30 m segment, blocked: {:?} us, {:?}",
        started.elapsed().as_micros() / runs,
        check.stats
    );
    let free_route = [
        [-15.0, -5.0, 1.0],
        [-1.0, -5.0, 1.0],
        [-1.0, 5.0, 1.0],
        [-15.0, 5.0, 1.0],
    ];
    let started = Instant::now();
    for _ in 0..runs {
        check = map.check_route(&robot, &free_route)?;
    }
    println!(
        "check of a free 38 m route along the wall: {} us, {:?}",
        started.elapsed().as_micros() / runs,
        check.stats
    );

    for (name, options) in [
        ("planar (z = 1 m)", planar(&map, 1.0)),
        ("3D (whole window)", SearchOptions::default()),
    ] {
        let started = Instant::now();
        let outcome = map.find_detour(&robot, from, to, &options)?;
        let micros = started.elapsed().as_micros();
        let detour = outcome.found().ok_or("a detour")?;
        println!(
            "detour {name}: {micros} us, {} waypoints ({} on the lattice), {:.1} m, {:?}",
            detour.waypoints_m.len(),
            detour.lattice_path_m.len(),
            detour.length_m,
            detour.stats
        );
        assert!(map.check_route(&robot, &detour.waypoints_m)?.is_free());
    }
    Ok(())
}

#[test]
#[ignore = "a timing, not a test: run it in release"]
fn timing_of_a_failed_detour_by_budget() -> Result<(), Box<dyn std::error::Error>> {
    // A street-wide wall without a gap: every search fails, after its setup (the stencil and
    // the lattice steps, swept with parry, once per robot and start height: later searches
    // take them from the cache) and as many expansions as its budget allows.
    let mut map = map(0.2, 30.0, [0.0, 0.0, 1.0]);
    wall(&mut map, 0.0, None);
    let robot = Robot::capsule(0.3, 1.2)?;
    let (from, to) = ([-15.0, 0.0, 1.0], [15.0, 0.0, 1.0]);
    // Warm up once, so the first budget does not pay for page faults or the setup.
    map.find_detour(&robot, from, to, &planar(&map, 1.0))?;
    for budget in [1_u64, 10, 100, 2_000] {
        let mut options = planar(&map, 1.0);
        options.max_expansions = budget;
        let runs = 20;
        let started = Instant::now();
        for _ in 0..runs {
            let outcome = map.find_detour(&robot, from, to, &options)?;
            assert_eq!(
                outcome.reason(),
                Some(spade_geometry::NoDetourReason::BudgetExhausted {
                    max_expansions: budget
                })
            );
        }
        println!(
            "failed detour, budget {budget}: {} us",
            started.elapsed().as_micros() / runs
        );
    }
    // The same with a robot not seen before at each search: every one computes its setup.
    let mut options = planar(&map, 1.0);
    options.max_expansions = 1;
    let runs = 20_u32;
    let started = Instant::now();
    for run in 0..runs {
        let fresh = Robot::capsule(0.3 + 1e-6 * f64::from(run + 1), 1.2)?;
        map.find_detour(&fresh, from, to, &options)?;
    }
    println!(
        "failed detour, budget 1, setup computed: {} us",
        started.elapsed().as_micros() / u128::from(runs)
    );
    Ok(())
}

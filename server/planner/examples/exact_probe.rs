use std::time::Instant;
use spade_model::Layer;
use spade_planner::{MemoryScene, Planner, PlannerKind, PlanOptions, PoseIndex, Overlay};
use spade_sim::{City, CityConfig, IrregularConfig};
use std::sync::Arc;

fn main() {
    let targets: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(10_000);
    let irregular = std::env::args().nth(2).is_some_and(|a| a == "irregular");
    let t = Instant::now();
    let city = if irregular { City::irregular(&IrregularConfig { targets, seed: 42, extra_edges: 0 }) } else { City::generate(&CityConfig { targets, seed: 42, extra_edges: 0 }) };
    let scene = MemoryScene::new(city.nodes.clone(), city.edges.clone()).unwrap();
    eprintln!("city {:?} in {:?}", city.counts().total_nodes(), t.elapsed());
    let t = Instant::now();
    let (overlay, _) = Overlay::build(&scene).unwrap();
    eprintln!("overlay build {:?}: nodes {} arcs {} cells {}", t.elapsed(), overlay.nodes().node_count(), overlay.nodes().arc_count(), overlay.cells().len());
    if std::env::var("GROUPS").is_ok() { groups_experiment(&overlay, &city); return; }
    let index = Arc::new(PoseIndex::build(&scene).unwrap());
    let mut spade = Planner::with_parts(&scene, index.clone(), Some(Arc::new(overlay)), PlannerKind::Spade).unwrap();
    let mut paper = Planner::with_index(&scene, index.clone(), PlannerKind::Paper).unwrap();
    let mut flat = Planner::with_index(&scene, index.clone(), PlannerKind::FlatSubsampled).unwrap();
    let poses: Vec<_> = city.nodes.iter().filter(|n| n.layer() == Layer::Pose).collect();
    let targets: Vec<_> = city.nodes.iter().filter(|n| n.layer() == Layer::Target).collect();
    let mut rng = 12345u64;
    let mut next = || { rng ^= rng << 13; rng ^= rng >> 7; rng ^= rng << 17; rng };
    let mut times = [vec![], vec![], vec![]];
    let mut ratios = vec![];
    let mut settled = vec![];
    let mut fails: std::collections::BTreeMap<String, usize> = Default::default();
    for _ in 0..200 {
        let s = poses[(next() % poses.len() as u64) as usize];
        let g = targets[(next() % targets.len() as u64) as usize];
        let goal = format!("GoTo #{}", g.id);
        let start = [s.position[0], s.position[1], s.position[2], 0.0];
        let o = PlanOptions::default();
        let mut costs = [f64::NAN; 3];
        for (k, p) in [&mut spade, &mut paper, &mut flat].into_iter().enumerate() {
            let t = Instant::now();
            let r = p.plan(&scene, start, &goal, &o);
            times[k].push(t.elapsed().as_secs_f64() * 1e6);
            if let Ok(r) = &r { costs[k] = r.cost_m; if k == 0 { settled.push(r.touched().nodes_settled); } } else if k == 2 { *fails.entry(r.as_ref().err().map(|e| e.to_string().split(':').last().unwrap_or("").chars().take(40).collect::<String>()).unwrap_or_default()).or_insert(0) += 1; }
        }
        if costs[1].is_finite() && costs[2].is_finite() { ratios.push(costs[1] / costs[2]); }
        if costs[0].is_finite() != costs[2].is_finite() || (costs[0]-costs[2]).abs() > 1e-6 * costs[2].max(1.0) { eprintln!("MISMATCH {goal} {costs:?}"); }
    }
    eprintln!("flat failures: {fails:?}");
    for t in &mut times { t.sort_by(f64::total_cmp); }
    ratios.sort_by(f64::total_cmp); settled.sort();
    eprintln!("p50 us: spade {:.0} paper {:.0} flat-sub {:.0}; p90 spade {:.0}; speedup {:.1}x; paper ratio median {:.3} max {:.3} answered {}/200; settled p50 {}",
      times[0][100], times[1][100], times[2][100], times[0][180], times[2][100]/times[0][100], ratios.get(ratios.len()/2).copied().unwrap_or(f64::NAN), ratios.last().copied().unwrap_or(f64::NAN), ratios.len(), settled[settled.len()/2]);
}

#[allow(dead_code)]
pub fn groups_experiment(overlay: &Overlay, city: &City) {
    use std::collections::HashMap;
    let pos: HashMap<u64, [f64; 3]> = city.nodes.iter().map(|n| (n.id.0, n.position)).collect();
    let cells = overlay.cells();
    for g in [8usize, 16, 32, 64, 128, 256] {
        // k-d split of cell indexes by target centre
        let mut idx: Vec<usize> = (0..cells.len()).collect();
        let mut group = vec![0usize; cells.len()];
        fn split(idx: &mut [usize], g: usize, depth: usize, cells: &[std::sync::Arc<spade_planner::Cell>], pos: &HashMap<u64,[f64;3]>, next: &mut usize, group: &mut [usize]) {
            if idx.len() <= g { for &i in idx.iter() { group[i] = *next; } *next += 1; return; }
            let axis = depth % 2;
            idx.sort_by(|a, b| pos[&cells[*a].target][axis].total_cmp(&pos[&cells[*b].target][axis]));
            let mid = idx.len() / 2;
            let (l, r) = idx.split_at_mut(mid);
            split(l, g, depth + 1, cells, pos, next, group);
            split(r, g, depth + 1, cells, pos, next, group);
        }
        let mut next = 0;
        split(&mut idx, g, 0, cells, &pos, &mut next, &mut group);
        let cell_of: HashMap<u64, usize> = cells.iter().enumerate().map(|(i, c)| (c.target, i)).collect();
        let mut boundary: Vec<std::collections::BTreeSet<u64>> = vec![Default::default(); next];
        for (i, c) in cells.iter().enumerate() {
            for arc in &c.crossings {
                let j = cell_of[&arc.to_target];
                if group[i] != group[j] { boundary[group[i]].insert(arc.from); }
            }
        }
        let nodes: usize = boundary.iter().map(|b| b.len()).sum();
        let entries: usize = boundary.iter().map(|b| b.len() * b.len()).sum();
        let max = boundary.iter().map(|b| b.len()).max().unwrap_or(0);
        eprintln!("G={g}: groups {next} top nodes {nodes} clique entries {entries} max boundary {max}");
    }
}

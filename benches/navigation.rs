//! Navigation benchmarks (criterion, release): building the obstacle map from one million scene
//! points of a 20 x 20 m level, path queries across its ~200 x 200 cell map with the paper's
//! heuristic and with plain A*, and signed-distance queries (exact parry3d vs the sampled grid).
//!
//! Before measuring, the path benchmark prints both planners' length, minimum clearance and time
//! for the same query side by side.

use std::hint::black_box;
use std::time::Instant;

use bevy::math::{Affine3A, Vec2, Vec3};
use bevy_hosig::humanoid::build_humanoid_mesh;
use bevy_hosig::nav::{FloorHeight, KeyPoint, MapConfig, NavScene, ObstacleMap, PathConfig, PlannerConfig, plan_route};
use bevy_hosig::procedural::{ApartmentConfig, generate_apartment};
use bevy_hosig::scene::objects::object_mesh;
use bevy_hosig::scene::points::{PointCloudConfig, sample_scene, sample_surface_count};
use bevy_hosig::scene::sdf::{SceneSdf, SdfGrid};
use bevy_hosig::skeleton::Skeleton;
use criterion::{Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SEED: u64 = 100_042;

fn level() -> (bevy_hosig::procedural::Apartment, bevy_hosig::scene::TriangleScene) {
    let config = ApartmentConfig { width: Some(20.0), depth: Some(20.0), rooms: Some(9), ..Default::default() };
    let apartment = generate_apartment(SEED, &config).expect("a 20 x 20 m apartment");
    let scene = apartment.to_scene().expect("its triangles");
    (apartment, scene)
}

fn map_build(c: &mut Criterion) {
    let (_, scene) = level();
    // One million points as the sampler makes them (object by object, triangle by triangle): the
    // scene's own cloud, cut or topped up to exactly 1,000,000 with area-weighted surface samples.
    let mut points = sample_scene(&scene, &PointCloudConfig { seed: SEED, ..Default::default() }).unwrap();
    points.positions.truncate(1_000_000);
    points.normals.truncate(1_000_000);
    let extra = sample_surface_count(&scene, 1_000_000 - points.positions.len(), 1);
    points.positions.extend(&extra.positions);
    points.normals.extend(&extra.normals);
    // The same points in random order (no locality at all), for comparison.
    let (mut positions, mut normals) = (points.positions.clone(), points.normals.clone());
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for i in (1..positions.len()).rev() {
        let j = rng.random_range(0..=i);
        positions.swap(i, j);
        normals.swap(i, j);
    }
    let mut group = c.benchmark_group("map");
    group.sample_size(30);
    group.bench_function("build_1m_points_20x20m", |b| {
        b.iter(|| {
            ObstacleMap::from_points(black_box(&points.positions), Some(&points.normals), MapConfig::default()).unwrap()
        })
    });
    group.bench_function("build_1m_shuffled_points_20x20m", |b| {
        b.iter(|| ObstacleMap::from_points(black_box(&positions), Some(&normals), MapConfig::default()).unwrap())
    });
    group.finish();
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time_ms(runs: usize, f: &mut dyn FnMut()) -> f64 {
    median(
        (0..runs)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect(),
    )
}

fn path_query(c: &mut Criterion) {
    use bevy_hosig::nav::astar::plan_cells;
    use bevy_hosig::nav::path::{densify, polyline_clearance, relax, shortcut, sparsify};

    let (apartment, scene) = level();
    let points = sample_scene(&scene, &PointCloudConfig { seed: SEED, ..Default::default() }).unwrap();
    let map = ObstacleMap::from_scene_points(&points, MapConfig::default()).unwrap();
    map.regions();
    map.centre_distances();
    let (w, h) = map.size();
    let keys = |a: Vec2, b: Vec2| [KeyPoint { position: a, height: None }, KeyPoint { position: b, height: None }];
    let fp: Vec<Vec2> = apartment.metadata.free_points.iter().map(|p| Vec2::from_array(*p)).collect();
    // The worst case: the two free points farthest apart, corner to corner through several rooms.
    let mut pair = (fp[0], fp[1]);
    for a in &fp {
        for b in &fp {
            if (*a - *b).length() > (pair.0 - pair.1).length() {
                pair = (*a, *b);
            }
        }
    }
    let far = keys(pair.0, pair.1);
    eprintln!(
        "map {w} x {h} cells; farthest pair {:?} -> {:?} ({:.1} m apart)",
        pair.0,
        pair.1,
        (pair.0 - pair.1).length()
    );
    let unrelaxed = PathConfig { relax_clearance: 0.0, ..Default::default() };
    let planners = [
        ("heuristic + coarse pass", PlannerConfig::default()),
        ("heuristic, no coarse", PlannerConfig { coarse: false, ..Default::default() }),
        ("plain A* (Euclidean)", PlannerConfig::plain()),
    ];
    for (name, planner) in &planners {
        let route = plan_route(&map, &far, planner, &PathConfig::default()).unwrap();
        let raw = plan_route(&map, &far, planner, &unrelaxed).unwrap();
        let full = time_ms(50, &mut || {
            black_box(plan_route(&map, &far, planner, &PathConfig::default()).unwrap());
        });
        let search = time_ms(50, &mut || {
            black_box(plan_cells(&map, map.cell_of(pair.0).unwrap(), map.cell_of(pair.1).unwrap(), planner).unwrap());
        });
        eprintln!(
            "  {name:24} length {:6.2} m  min clearance {:.3} m (unrelaxed {:.3} m)  expanded {:6}  search {search:.3} ms  route {full:.3} ms",
            route.length, route.min_clearance, raw.min_clearance, route.expanded
        );
    }
    // The coarse graph is built once per map (and after changes), like the distance field.
    let built = time_ms(20, &mut || {
        black_box(bevy_hosig::nav::coarse::CoarseGraph::build(&map));
    });
    let graph = map.coarse_graph();
    eprintln!(
        "  coarse graph: {} components, {} portals, {}-cell clusters, built in {built:.3} ms",
        graph.component_count(),
        graph.portals().len(),
        graph.cluster_side()
    );
    // Where the time goes, for the paper's planner.
    let (ca, cb) = (map.cell_of(pair.0).unwrap(), map.cell_of(pair.1).unwrap());
    let cells = plan_cells(&map, ca, cb, &PlannerConfig::default()).unwrap().unwrap().cells;
    let dense: Vec<Vec2> = cells.iter().map(|c| map.center_of(*c)).collect();
    let pulled = densify(&shortcut(&map, &dense, 0.4), 0.2);
    let mut relaxed = pulled.clone();
    relax(&map, &mut relaxed, 0.4, 12);
    let sparse = sparsify(&map, &relaxed, 0.5);
    let pulling = time_ms(30, &mut || {
        black_box(densify(&shortcut(&map, &dense, 0.4), 0.2));
    });
    let relaxing = time_ms(30, &mut || {
        let mut d = pulled.clone();
        relax(&map, &mut d, 0.4, 12);
        black_box(d);
    });
    let sparsing = time_ms(30, &mut || {
        black_box(sparsify(&map, &relaxed, 0.5));
    });
    let clearing = time_ms(30, &mut || {
        black_box(polyline_clearance(&map, &sparse, 5.0));
    });
    eprintln!(
        "  after the search (median ms): string pulling {pulling:.3}, relaxation {relaxing:.3}, waypoints {sparsing:.3}, clearance {clearing:.3}"
    );
    // Typical queries across the map: 20 random pairs of free points at least 10 m apart.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut pairs = Vec::new();
    while pairs.len() < 20 {
        let (a, b) = (fp[rng.random_range(0..fp.len())], fp[rng.random_range(0..fp.len())]);
        if (a - b).length() >= 10.0 {
            pairs.push(keys(a, b));
        }
    }
    let mut median_pair = 0;
    for (p, (name, planner)) in planners.iter().enumerate() {
        let (mut times, mut clear, mut length, mut expanded) = (Vec::new(), Vec::new(), 0.0, Vec::new());
        for k in &pairs {
            let r = plan_route(&map, k, planner, &PathConfig::default()).unwrap();
            clear.push(r.min_clearance as f64);
            length += r.length;
            expanded.push(r.expanded as f64);
            times.push(time_ms(15, &mut || {
                black_box(plan_route(&map, k, planner, &PathConfig::default()).unwrap());
            }));
        }
        if p == 0 {
            let mut order: Vec<usize> = (0..times.len()).collect();
            order.sort_by(|a, b| times[*a].total_cmp(&times[*b]));
            median_pair = order[order.len() / 2];
        }
        eprintln!(
            "  20 pairs >= 10 m, {name:24}: median route {:.3} ms (max {:.3}), median expanded {:.0}, median min clearance {:.3} m, mean length {:.2} m",
            median(times.clone()),
            times.iter().copied().fold(0.0, f64::max),
            median(expanded),
            median(clear),
            length / 20.0
        );
    }
    let typical = pairs[median_pair];
    eprintln!("  median pair (coarse pass): {:?} -> {:?}", typical[0].position, typical[1].position);
    let mut group = c.benchmark_group("path");
    group.sample_size(50);
    group.bench_function("heuristic_200x200_farthest", |b| {
        b.iter(|| plan_route(&map, black_box(&far), &PlannerConfig::default(), &PathConfig::default()).unwrap())
    });
    group.bench_function("heuristic_search_only_200x200_farthest", |b| {
        b.iter(|| plan_cells(&map, black_box(ca), cb, &PlannerConfig::default()).unwrap())
    });
    group.bench_function("plain_astar_200x200_farthest", |b| {
        b.iter(|| plan_route(&map, black_box(&far), &PlannerConfig::plain(), &PathConfig::default()).unwrap())
    });
    group.bench_function("heuristic_no_coarse_200x200_farthest", |b| {
        let planner = PlannerConfig { coarse: false, ..Default::default() };
        b.iter(|| plan_route(&map, black_box(&far), &planner, &PathConfig::default()).unwrap())
    });
    group.bench_function("heuristic_200x200_median_pair", |b| {
        b.iter(|| plan_route(&map, black_box(&typical), &PlannerConfig::default(), &PathConfig::default()).unwrap())
    });
    group.bench_function("heuristic_200x200_20_pairs", |b| {
        b.iter(|| {
            for k in &pairs {
                black_box(plan_route(&map, k, &PlannerConfig::default(), &PathConfig::default()).unwrap());
            }
        })
    });
    group.finish();
}

fn sdf_queries(c: &mut Criterion) {
    let (apartment, scene) = level();
    let t = Instant::now();
    let sdf = SceneSdf::new(&scene).unwrap();
    eprintln!(
        "SceneSdf::new: {:.1} ms for {} triangles, pieces {:?}",
        t.elapsed().as_secs_f64() * 1e3,
        scene.triangle_count(),
        sdf.piece_counts()
    );
    // The per-frame workload: our humanoid's vertices, standing at a table with its hands over and
    // into the top (rest pose, arms out).
    let table = apartment.metadata.surfaces.iter().find(|s| s.furniture.contains("dining_table")).expect("a table");
    let edge = Vec3::new((table.min[0] + table.max[0]) * 0.5, 0.0, table.min[1] - 0.15);
    let body: Vec<Vec3> = build_humanoid_mesh(&Skeleton::canonical())
        .positions
        .iter()
        .map(|p| Vec3::new(p.x, p.y - 0.62, p.z) + edge) // crouched so the hands reach the top
        .collect();
    let inside = body.iter().filter(|p| sdf.is_inside(**p)).count();
    eprintln!("body: {} vertices, {} inside the scene", body.len(), inside);
    let bounds = scene.bounds();
    let grid = SdfGrid::new(&sdf, bounds, 0.02, 0.3).unwrap();
    // Warm the bricks the body touches (a character's neighbourhood is reused frame after frame).
    let t = Instant::now();
    for p in &body {
        black_box(grid.signed_distance(*p));
    }
    eprintln!(
        "grid bricks for the body filled in {:.1} ms ({:?} filled)",
        t.elapsed().as_secs_f64() * 1e3,
        grid.filled_bricks()
    );
    let worst = body
        .iter()
        .map(|p| (grid.signed_distance(*p) - sdf.signed_distance_clamped(*p, 0.3)).abs())
        .fold(0.0f32, f32::max);
    eprintln!("grid vs exact (clamped to 0.3 m): largest difference {:.4} m", worst);
    let mut group = c.benchmark_group("sdf");
    group.sample_size(20);
    group.bench_function("exact_signed_distance_body", |b| {
        b.iter(|| body.iter().map(|p| sdf.signed_distance(*p)).sum::<f32>())
    });
    group.bench_function("exact_clamped_0.3m_body", |b| {
        b.iter(|| body.iter().map(|p| sdf.signed_distance_clamped(*p, 0.3)).sum::<f32>())
    });
    group.bench_function("grid_2cm_body", |b| b.iter(|| body.iter().map(|p| grid.signed_distance(*p)).sum::<f32>()));
    group.finish();
}

/// Moving one object in a live level (what the plugin does on the main thread when game code moves
/// an object or a task puts one down): the default apartment (the crowd benchmark's level), a
/// bottle moved between two table spots.
fn dynamic_scene(c: &mut Criterion) {
    let apartment = generate_apartment(7, &ApartmentConfig::default()).expect("the default apartment");
    let metadata = apartment.metadata.clone();
    let b = &metadata.bounds;
    let map = MapConfig {
        floor: FloorHeight::At(metadata.floor_height),
        bounds: Some([Vec2::new(b.min[0], b.min[2]), Vec2::new(b.max[0], b.max[2])]),
        ..MapConfig::default()
    };
    let mut nav = NavScene::new(apartment.to_scene().unwrap(), PointCloudConfig::default(), map).unwrap();
    let (meshes, _) = object_mesh("bottle").expect("the bottle mesh");
    let (p, tri) = bevy_hosig::task::testing::merge(&meshes.iter().map(|(_, m)| m).collect::<Vec<_>>());
    let s = &metadata.surfaces[0];
    let at = |u: f32| Vec3::new(s.min[0] + (s.max[0] - s.min[0]) * u, s.height, (s.min[1] + s.max[1]) * 0.5);
    let (a, bb) = (Affine3A::from_translation(at(0.3)), Affine3A::from_translation(at(0.7)));
    let t = Instant::now();
    let (id, _) = nav.add_object("object:bottle", &p, &tri, a).unwrap();
    eprintln!(
        "dynamic: {} scene points, {} triangles; adding a bottle took {:.2} ms",
        nav.points().len(),
        nav.scene().triangle_count(),
        t.elapsed().as_secs_f64() * 1e3
    );
    let mut group = c.benchmark_group("dynamic");
    group.sample_size(50);
    let mut flip = false;
    group.bench_function("move_bottle_default_apartment", |bench| {
        bench.iter(|| {
            flip = !flip;
            black_box(nav.move_object(id, if flip { bb } else { a }).unwrap())
        })
    });
    group.finish();
}

criterion_group!(benches, map_build, path_query, sdf_queries, dynamic_scene);
criterion_main!(benches);

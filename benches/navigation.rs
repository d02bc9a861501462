//! Navigation benchmarks (criterion, release): building the obstacle map from one million scene
//! points of a 20 x 20 m level, path queries across its ~200 x 200 cell map with the paper's
//! heuristic and with plain A*, and signed-distance queries (exact parry3d vs the sampled grid).
//!
//! Before measuring, the path benchmark prints both planners' length, minimum clearance and time
//! for the same query side by side.

use std::hint::black_box;
use std::time::Instant;

use bevy::math::{Vec2, Vec3};
use bevy_hosig::nav::{KeyPoint, MapConfig, ObstacleMap, PathConfig, PlannerConfig, plan_route};
use bevy_hosig::scene::points::{PointCloudConfig, sample_scene, sample_surface_count};
use bevy_hosig::scene::procedural::{ApartmentConfig, generate_apartment};
use bevy_hosig::scene::sdf::{SceneSdf, SdfGrid};
use criterion::{Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SEED: u64 = 100_042;

fn level() -> (bevy_hosig::scene::procedural::Apartment, bevy_hosig::scene::TriangleScene) {
    let config = ApartmentConfig { width: Some(20.0), depth: Some(20.0), rooms: Some(9), ..Default::default() };
    let apartment = generate_apartment(SEED, &config).expect("a 20 x 20 m apartment");
    let scene = apartment.to_scene().expect("its triangles");
    (apartment, scene)
}

fn map_build(c: &mut Criterion) {
    let (_, scene) = level();
    let points = sample_surface_count(&scene, 1_000_000, 1);
    let mut group = c.benchmark_group("map");
    group.sample_size(30);
    group.bench_function("build_1m_points_20x20m", |b| {
        b.iter(|| ObstacleMap::from_scene_points(black_box(&points), MapConfig::default()).unwrap())
    });
    group.finish();
}

fn path_query(c: &mut Criterion) {
    let (apartment, scene) = level();
    let points = sample_scene(&scene, &PointCloudConfig { seed: SEED, ..Default::default() }).unwrap();
    let map = ObstacleMap::from_scene_points(&points, MapConfig::default()).unwrap();
    map.regions();
    map.centre_distances();
    // Across the level: the two free points farthest apart.
    let fp: Vec<Vec2> = apartment.metadata.free_points.iter().map(|p| Vec2::from_array(*p)).collect();
    let mut pair = (fp[0], fp[1]);
    for a in &fp {
        for b in &fp {
            if (*a - *b).length() > (pair.0 - pair.1).length() {
                pair = (*a, *b);
            }
        }
    }
    let keys = [KeyPoint { position: pair.0, height: None }, KeyPoint { position: pair.1, height: None }];
    let (w, h) = map.size();
    eprintln!("map {w} x {h} cells; query {:?} -> {:?} ({:.1} m apart)", pair.0, pair.1, (pair.0 - pair.1).length());
    for (name, planner) in
        [("heuristic (paper)", PlannerConfig::default()), ("plain A* (Euclidean)", PlannerConfig::plain())]
    {
        let route = plan_route(&map, &keys, &planner, &PathConfig::default()).unwrap();
        let runs = 50;
        let mut times: Vec<f64> = (0..runs)
            .map(|_| {
                let t = Instant::now();
                black_box(plan_route(&map, &keys, &planner, &PathConfig::default()).unwrap());
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        times.sort_by(f64::total_cmp);
        eprintln!(
            "{name:22} length {:6.2} m  min clearance {:.3} m  expanded {:6}  median {:.3} ms",
            route.length,
            route.min_clearance,
            route.expanded,
            times[runs / 2]
        );
    }
    // Where the time goes, for the paper's planner: search, relaxation, waypoints, clearance.
    {
        use bevy_hosig::nav::astar::plan_cells;
        use bevy_hosig::nav::path::{densify, polyline_clearance, relax, shortcut, sparsify};
        let (ca, cb) = (map.cell_of(pair.0).unwrap(), map.cell_of(pair.1).unwrap());
        let time = |f: &mut dyn FnMut()| {
            let mut t: Vec<f64> = (0..30)
                .map(|_| {
                    let s = Instant::now();
                    f();
                    s.elapsed().as_secs_f64() * 1e3
                })
                .collect();
            t.sort_by(f64::total_cmp);
            t[15]
        };
        let cells = plan_cells(&map, ca, cb, &PlannerConfig::default()).unwrap().unwrap().cells;
        let dense: Vec<Vec2> = cells.iter().map(|c| map.center_of(*c)).collect();
        let pulled = densify(&shortcut(&map, &dense, 0.4), 0.2);
        let mut relaxed = pulled.clone();
        relax(&map, &mut relaxed, 0.4, 12);
        let sparse = sparsify(&map, &relaxed, 0.5);
        let search = time(&mut || {
            black_box(plan_cells(&map, ca, cb, &PlannerConfig::default()).unwrap());
        });
        let pulling = time(&mut || {
            black_box(densify(&shortcut(&map, &dense, 0.4), 0.2));
        });
        let relaxing = time(&mut || {
            let mut d = pulled.clone();
            relax(&map, &mut d, 0.4, 12);
            black_box(d);
        });
        let sparsing = time(&mut || {
            black_box(sparsify(&map, &relaxed, 0.5));
        });
        let clearing = time(&mut || {
            black_box(polyline_clearance(&map, &sparse, 5.0));
        });
        eprintln!(
            "phases (median ms): search {search:.3}, string pulling {pulling:.3}, relax {relaxing:.3}, waypoints {sparsing:.3}, clearance {clearing:.3}"
        );
    }
    let mut group = c.benchmark_group("path");
    group.sample_size(50);
    group.bench_function("heuristic_200x200", |b| {
        b.iter(|| plan_route(&map, black_box(&keys), &PlannerConfig::default(), &PathConfig::default()).unwrap())
    });
    group.bench_function("plain_astar_200x200", |b| {
        b.iter(|| plan_route(&map, black_box(&keys), &PlannerConfig::plain(), &PathConfig::default()).unwrap())
    });
    group.finish();
}

fn sdf_queries(c: &mut Criterion) {
    let (apartment, scene) = level();
    let sdf = SceneSdf::new(&scene).unwrap();
    // A body-sized cloud (10,000 points) standing next to a table: the per-frame workload.
    let table = apartment.metadata.surfaces.iter().find(|s| s.height > 0.7).expect("a table");
    let centre = Vec3::new(table.min[0], 0.9, table.min[1]);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let body: Vec<Vec3> = (0..10_000)
        .map(|_| {
            centre + Vec3::new(rng.random_range(-0.3..0.3), rng.random_range(-0.9..0.9), rng.random_range(-0.3..0.3))
        })
        .collect();
    let bounds = scene.bounds();
    let grid = SdfGrid::new(&sdf, bounds, 0.02, 0.3).unwrap();
    // Warm the bricks the cloud touches (a character's neighbourhood is reused frame after frame).
    for p in &body {
        black_box(grid.signed_distance(*p));
    }
    let mut group = c.benchmark_group("sdf");
    group.sample_size(20);
    group.bench_function("exact_signed_distance_10k", |b| {
        b.iter(|| body.iter().map(|p| sdf.signed_distance(*p)).sum::<f32>())
    });
    group.bench_function("exact_clamped_0.3m_10k", |b| {
        b.iter(|| body.iter().map(|p| sdf.signed_distance_clamped(*p, 0.3)).sum::<f32>())
    });
    group.bench_function("grid_2cm_10k", |b| b.iter(|| body.iter().map(|p| grid.signed_distance(*p)).sum::<f32>()));
    group.finish();
}

criterion_group!(benches, map_build, path_query, sdf_queries);
criterion_main!(benches);

//! Identities of the balance's kernels that the budget alone cannot show: a glossy arrival's
//! diffuse and specular parts send what the whole arrival would (issue 15), and a patch holds
//! the points it is named for, at either patch size.

use fiat::glam::DVec3;
use fiat::kernel::{Arrival, Hit, HitBins, Outlet, Tally, Transport};
use fiat::{scenes, SolveOptions, Solver};
use std::collections::HashMap;

/// An outlet that sums what it is given per beam, and what escapes or meets a triangle.
#[derive(Default)]
struct Sums {
    tally: Tally,
    beams: HashMap<usize, DVec3>,
    escaped: DVec3,
    arrived: DVec3,
}

impl Outlet for Sums {
    fn tally(&mut self) -> &mut Tally {
        &mut self.tally
    }
    fn deposit(&mut self, _slot: usize, index: usize, power: DVec3) {
        *self.beams.entry(index).or_default() += power;
    }
    fn hit(&mut self, arrival: Arrival) {
        self.arrived += arrival.power;
    }
    fn escape(&mut self, power: DVec3) {
        self.escaped += power;
    }
}

fn solver(scene: &fiat::Scene) -> Solver {
    let options = SolveOptions::default()
        .with_directions(192)
        .with_sexels(4)
        .with_max_depth(2);
    Solver::new(scene, options).unwrap()
}

/// Distributes `hits` of `leaf` into every direction, booking each, into one outlet.
fn send(tr: &Transport<'_>, leaf: usize, hits: &[Hit]) -> Sums {
    let mut out = Sums::default();
    for h in hits {
        tr.book_hit(h, &mut out.tally);
        tr.distrib_light(leaf, h, 0..tr.dirs.len(), &mut out);
    }
    out
}

#[test]
fn a_glossy_arrival_sends_in_two_parts_what_it_sends_whole() {
    let scene = scenes::cornell_glossy();
    let glossy = scene
        .materials
        .iter()
        .position(|m| m.ks.max_element() > 0.0)
        .unwrap() as u32;
    let solver = solver(&scene);
    let tr = solver.transport();
    let power = DVec3::new(0.7, 1.1, 1.9);
    let mut checked = 0;
    for (ti, t) in scene.triangles.iter().enumerate() {
        if t.material != glossy {
            continue;
        }
        let tri = ti as u32;
        let point = (t.triangle.v[0] + t.triangle.v[1] + t.triangle.v[2]) / 3.0;
        let normal = tr.facets[ti].normal;
        let leaf = tr.octree.locate(point, normal);
        // Light travelling onto the front side, from several directions.
        for d in (0..tr.dirs.len()).step_by(7) {
            let travel = tr.dirs.get(d);
            if travel.dot(normal) > -0.2 {
                continue;
            }
            let arrival = Arrival {
                triangle: tri,
                dir: d as u32,
                point,
                power,
                patch: tr.patch_of(leaf, tri, point),
            };
            let mut bins = HitBins::default();
            bins.add(arrival, &tr);
            // The arrival's power, once, however many bins share it.
            assert!((bins.power() - power).abs().max_element() < 1e-15);
            let mut parts = Vec::new();
            bins.drain_into(&tr, leaf, &mut parts);
            assert_eq!(parts.len(), 2, "a diffuse part and a specular part");
            let mut whole = tr.make_hit(tri, parts[0].point, travel, power);
            whole.footprint = parts[0].footprint;
            let (a, b) = (send(&tr, leaf, &[whole]), send(&tr, leaf, &parts));
            // Booked once: the same incident and expected power, one hit more.
            assert_eq!(a.tally.incident, b.tally.incident);
            assert_eq!(a.tally.expected, b.tally.expected);
            assert_eq!(a.tally.hits + 1, b.tally.hits);
            // What is sent or clipped is the same; the lobe's far tail moves from sent to
            // clipped, a part in 1e-5 of the specular power at most.
            let total = |s: &Sums| s.tally.reflected + s.tally.clipped;
            assert!((total(&a) - total(&b)).abs().max_element() < 1e-12 * power.z);
            let tail = b.tally.clipped - a.tally.clipped;
            assert!(tail.min_element() >= -1e-15 && tail.max_element() < 1e-5 * power.z);
            // And it goes to the same beams, escapes and triangles, to the tail.
            let mut diff = (a.escaped - b.escaped).abs() + (a.arrived - b.arrived).abs();
            for (k, p) in &a.beams {
                diff += (*p - b.beams.get(k).copied().unwrap_or_default()).abs();
            }
            for (k, p) in &b.beams {
                if !a.beams.contains_key(k) {
                    diff += p.abs();
                }
            }
            assert!(diff.max_element() <= 2e-5 * power.z, "{diff}");
            checked += 1;
        }
    }
    assert!(checked > 10, "{checked}");
}

#[test]
fn a_diffuse_arrival_is_one_bin_and_is_booked_once() {
    let scene = scenes::cornell_box();
    let solver = solver(&scene);
    let tr = solver.transport();
    let t = &scene.triangles[0];
    let point = (t.triangle.v[0] + t.triangle.v[1] + t.triangle.v[2]) / 3.0;
    let normal = tr.facets[0].normal;
    let leaf = tr.octree.locate(point, normal);
    let d = (0..tr.dirs.len())
        .find(|&d| tr.dirs.get(d).dot(normal) < -0.5)
        .unwrap();
    let mut bins = HitBins::default();
    for k in 0..3 {
        bins.add(
            Arrival {
                triangle: 0,
                dir: d as u32,
                point,
                power: DVec3::splat(1.0 + k as f64),
                patch: tr.patch_of(leaf, 0, point),
            },
            &tr,
        );
    }
    assert_eq!(bins.len(), 1);
    assert_eq!(bins.power(), DVec3::splat(6.0));
    let mut hits = Vec::new();
    bins.drain_into(&tr, leaf, &mut hits);
    let out = send(&tr, leaf, &hits);
    assert_eq!(out.tally.incident, DVec3::splat(6.0));
}

#[test]
fn a_patch_holds_the_points_it_is_named_for() {
    // The Cornell box's walls are whole-sexel patches, scene 1's small triangles half-sexel.
    let mut splits = [0usize; 3];
    for scene in [scenes::cornell_box(), scenes::scene1()] {
        let solver = solver(&scene);
        let tr = solver.transport();
        for (ti, t) in scene.triangles.iter().enumerate().step_by(3) {
            let tri = ti as u32;
            let v = t.triangle.v;
            for leaf in 0..tr.octree.leaves().len() {
                if !tr.octree.leaf_triangles(leaf).contains(&tri) {
                    continue;
                }
                splits[tr.patch_split(leaf, tri)] += 1;
                let bounds = tr.octree.leaf(leaf).bounds;
                for i in 0..=8 {
                    for j in 0..=8 - i {
                        let (a, b) = (i as f32 / 8.0, j as f32 / 8.0);
                        let p = v[0] + (v[1] - v[0]) * a + (v[2] - v[0]) * b;
                        if !bounds.contains(p) {
                            continue;
                        }
                        let patch = tr.patch_of(leaf, tri, p);
                        let (square, axis, width) = tr.patch_box(leaf, tri, patch);
                        assert_eq!(axis, tr.facets[ti].dominant);
                        assert!(square.contains(p), "{p} outside {square:?}");
                        let side = tr.octree.leaf(leaf).side() / tr.layout.sexels() as f32;
                        let n = tr.patch_split(leaf, tri) as f32;
                        assert!((width - side / n).abs() <= 1e-6 * side);
                    }
                }
            }
        }
    }
    assert!(splits[1] > 0 && splits[2] > 0, "{splits:?}");
}

/// The floor leaf of a terrain room under `(x, z)`, its grouped facets there, and a direction
/// of travel onto the floor.
fn floor_leaf(tr: &Transport<'_>, scene: &fiat::Scene, x: f32, z: f32) -> (usize, Vec<u32>, u32) {
    let below = fiat::glam::Vec3::new(x, 0.06, z);
    let leaf = tr.octree.locate(below, fiat::glam::Vec3::Y);
    let grouped: Vec<u32> = tr
        .octree
        .leaf_triangles(leaf)
        .iter()
        .copied()
        .filter(|&t| tr.facets[t as usize].group.is_some())
        .filter(|&t| {
            let v = scene.triangles[t as usize].triangle.v;
            tr.octree
                .leaf(leaf)
                .bounds
                .contains((v[0] + v[1] + v[2]) / 3.0)
        })
        .collect();
    let d = (0..tr.dirs.len())
        .find(|&d| tr.dirs.get(d).y < -0.9)
        .unwrap() as u32;
    (leaf, grouped, d)
}

#[test]
fn small_parallel_facets_merge_their_hits_and_keep_their_own_records() {
    // A floor of 4,500 small triangles: a leaf holds dozens, and those of one bucket of
    // normals (facet_groups) are one bin per patch, however many of them a patch holds.
    let scene = scenes::terrain_room("t", 48);
    let solver = solver(&scene);
    let tr = solver.transport();
    let (leaf, grouped, d) = floor_leaf(&tr, &scene, 0.3, 0.6);
    assert!(grouped.len() > 20, "{} grouped facets", grouped.len());
    let travel = tr.dirs.get(d as usize);
    for intra in [false, true] {
        let mut bins = HitBins::default();
        // Each bin's key and the points merged into it, in first-arrival order.
        let mut keys: Vec<((u32, u32), Vec<fiat::glam::Vec3>)> = Vec::new();
        let mut arrivals = Vec::new();
        for (k, &tri) in grouped.iter().enumerate() {
            let v = scene.triangles[tri as usize].triangle.v;
            let point = (v[0] + v[1] + v[2]) / 3.0;
            let patch = if intra {
                Arrival::GROUPED_INTRA | tr.square_of(leaf, tri, point, fiat::kernel::GROUP_SQUARES)
            } else {
                tr.patch_of(leaf, tri, point)
            };
            let power = DVec3::splat(1.0 + k as f64 % 3.0);
            let rep = tr.facets[tri as usize].group.unwrap();
            let same_side = travel.dot(tr.facets[rep as usize].normal) < 0.0;
            let key = (if same_side { rep } else { tri }, patch);
            match keys.iter_mut().find(|k| k.0 == key) {
                Some(k) => k.1.push(point),
                None => keys.push((key, vec![point])),
            }
            arrivals.push((tri, point, power));
            bins.add(
                Arrival {
                    triangle: tri,
                    dir: d,
                    point,
                    power,
                    patch,
                },
                &tr,
            );
        }
        let total: DVec3 = arrivals.iter().map(|a| a.2).sum();
        assert_eq!(bins.len(), keys.len(), "one bin a group and patch");
        assert!(bins.len() * 2 < grouped.len(), "{} bins", bins.len());
        assert!((bins.power() - total).abs().max_element() < 1e-12);
        // Shading's records keep every facet's own light.
        let mut tally = Tally::default();
        if intra {
            bins.record(&mut tally);
        } else {
            bins.record_all(&mut tally);
        }
        assert_eq!(tally.intra.len(), arrivals.len());
        for (key, power) in &tally.intra {
            let own = arrivals.iter().find(|a| a.0 == key.triangle).unwrap();
            assert_eq!(*power, own.2, "the record of facet {}", key.triangle);
        }
        // The hits carry the power, each from above every arrival merged into it (along its
        // normal, on the lit side), inside the leaf.
        let mut hits = Vec::new();
        bins.drain_into(&tr, leaf, &mut hits);
        let sent: DVec3 = hits.iter().map(|h| h.power).sum();
        assert!((sent - total).abs().max_element() < 1e-12);
        let bounds = tr.octree.leaf(leaf).bounds;
        assert_eq!(hits.len(), keys.len());
        for (h, (key, points)) in hits.iter().zip(&keys) {
            assert_eq!(h.triangle, key.0);
            assert!(bounds.contains(h.point));
            assert_eq!(h.footprint.is_some(), !intra);
            let n = tr.facets[h.triangle as usize].normal;
            for p in points {
                assert!(n.dot(h.point) >= n.dot(*p) - 1e-6, "under an arrival");
            }
        }
        // Distributed, they send out what they received times the floor's reflectance.
        let out = send(&tr, leaf, &hits);
        assert!((out.tally.incident - total).abs().max_element() < 1e-12);
        let kd = scene.materials[scene.triangles[grouped[0] as usize].material as usize].kd;
        let expect = total * kd.as_dvec3();
        assert!((out.tally.reflected - expect).abs().max_element() < 1e-9 * total.x);
    }
}

#[test]
fn a_room_of_grouped_facets_keeps_its_books() {
    // The budget of a solve whose floor merges its facets' hits balances as any other.
    let scene = scenes::terrain_room("t", 32);
    let mut solver = solver(&scene);
    let grouped = fiat::core::facet_groups::grouped(solver.transport().facets);
    assert!(grouped > 1000, "{grouped} grouped facets");
    solver.solve();
    let b = solver.report().budget;
    assert!(b.relative_imbalance() < 1e-9, "{}", b.relative_imbalance());
}

#[test]
fn the_tables_of_a_solve_stay_within_the_light_fields_size() {
    // Issue 15: the light field and the tables made for speed (every beam's path, every
    // source's run, the faces' crossings and cuts, the kept lobe sums) within twice the field. Scene 1 at these settings
    // took 2.017 times before the paths were capped; runs beyond the cap are traced each time,
    // the same light.
    let scene = scenes::scene1();
    let options = SolveOptions::default()
        .with_directions(48)
        .with_sexels(2)
        .with_max_depth(3)
        .with_max_objects(16);
    let mut solver = Solver::new(&scene, options).unwrap();
    solver.solve();
    let field = solver.field().bytes();
    let paths = solver.beam_paths().map_or(0, |p| p.bytes());
    let crossings = solver.transport().crossings.bytes();
    let sums = solver.reflectance().sums_bytes();
    let hits = solver.hit_paths().map_or(0, |p| p.bytes());
    assert!(
        paths + hits > field / 2,
        "the paths are kept: {paths} + {hits} of {field}"
    );
    assert!(hits > 0, "the hits' paths are kept: {hits}");
    assert!(sums > 0, "scene 1 is glossy: its lobe sums are kept");
    assert!(
        field + paths + hits + crossings + sums <= 2 * field,
        "field {field}, beam paths {paths}, hit paths {hits}, crossings {crossings}, lobe sums {sums}"
    );
}

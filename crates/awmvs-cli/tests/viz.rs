//! `awmvs viz` end to end (feature `viz`): a tiny synthetic scene, predict (built-in weights,
//! plane sweep) and fuse, then the recording decoded back with rerun's own decoder.
#![cfg(feature = "viz")]

mod common;
use common::{awmvs, check, text};

use awmvs_viz::rerun;

use rerun::StoreKind;
use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

const VIEWS: usize = 4;

/// `s/`: a synthetic scene; `p/`: depth and confidence maps of the built-in network, fused into
/// a cloud (a few hundred points at this size; the plane sweep leaves a few dozen).
fn result_folder(dir: &Path) {
    check(&awmvs(
        &[
            "synth", "--out", "s", "--views", "4", "--width", "64", "--height", "48", "--seed", "1",
        ],
        dir,
    ));
    predict(dir, "p", "network");
    check(&awmvs(&["fuse", "p"], dir));
}

fn predict(dir: &Path, out: &str, method: &str) {
    check(&awmvs(
        &[
            "predict",
            "s",
            "--out",
            out,
            "--method",
            method,
            "--views",
            "3",
            "--depth-num",
            "32",
        ],
        dir,
    ));
}

/// What a recording holds, per entity path (without the leading `/`).
#[derive(Debug, Default)]
struct Entity {
    /// Component identifiers, e.g. `Points3D:positions`.
    components: BTreeSet<String>,
    chunks: Vec<Chunk>,
}

/// The recording's entities, and the entity paths of the viewer layout (blueprint) sent with it.
fn decode(rrd: &Path) -> (BTreeMap<String, Entity>, BTreeSet<String>) {
    let file = std::fs::File::open(rrd).unwrap();
    let messages = DecoderApp::decode_eager(std::io::BufReader::new(file)).unwrap();
    let mut entities: BTreeMap<String, Entity> = BTreeMap::new();
    let mut layout = BTreeSet::new();
    let mut stores = Vec::new();
    let mut activations = 0;
    for msg in messages {
        match msg.unwrap() {
            LogMsg::SetStoreInfo(info) => {
                assert_eq!(info.info.application_id().as_str(), "awmvs");
                stores.push(info.info.store_id.clone());
            }
            LogMsg::ArrowMsg(store, arrow) => {
                let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
                let path = chunk.entity_path().to_string();
                let path = path.trim_start_matches('/').to_string();
                if store.kind() == StoreKind::Blueprint {
                    layout.insert(path);
                    continue;
                }
                let e = entities.entry(path).or_default();
                e.components
                    .extend(chunk.components().keys().map(|c| c.to_string()));
                e.chunks.push(chunk);
            }
            LogMsg::BlueprintActivationCommand(_) => activations += 1,
        }
    }
    // One recording and its layout (rerun's blueprint builder announces its store twice).
    stores.dedup();
    let kinds: Vec<StoreKind> = stores.iter().map(|s| s.kind()).collect();
    assert_eq!(kinds, [StoreKind::Recording, StoreKind::Blueprint]);
    assert_eq!(activations, 1);
    (entities, layout)
}

/// The views of a blueprint (`view/<uuid>` entities).
fn layout_views(layout: &BTreeSet<String>) -> usize {
    layout
        .iter()
        .filter(|p| p.strip_prefix("view/").is_some_and(|id| !id.contains('/')))
        .count()
}

/// Instances of `component` over all chunks of an entity.
fn count(e: &Entity, component: rerun::ComponentIdentifier) -> usize {
    e.chunks
        .iter()
        .filter_map(|c| c.raw_component_array(component))
        .map(|a| a.len())
        .sum()
}

/// Every value of `component` over all chunks of an entity.
fn values<C: rerun::Component + Clone>(
    e: &Entity,
    component: rerun::ComponentIdentifier,
) -> Vec<C> {
    e.chunks
        .iter()
        .flat_map(|c| {
            c.iter_component::<C>(component)
                .flat_map(|row| row.to_vec())
                .collect::<Vec<_>>()
        })
        .collect()
}

fn has(entities: &BTreeMap<String, Entity>, path: &str, component: &str) -> bool {
    entities
        .get(path)
        .is_some_and(|e| e.components.contains(component))
}

#[test]
fn viz_logs_cameras_images_depth_confidence_and_the_cloud() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    result_folder(dir);
    let o = awmvs(&["viz", "p", "--rrd", "out/p.rrd"], dir);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("wrote") && t.contains("rerun out/p.rrd"), "{t}");
    let rrd = dir.join("out/p.rrd");
    // Nothing but the recording (its temporary file was renamed).
    let names: Vec<_> = std::fs::read_dir(dir.join("out")).unwrap().collect();
    assert_eq!(names.len(), 1, "{names:?}");

    let (entities, layout) = decode(&rrd);
    // The layout: one 3D view, an image, depth and confidence tab per view, two configs.
    assert_eq!(layout_views(&layout), 1 + 3 * VIEWS + 2, "{layout:?}");
    let cams: BTreeSet<&str> = entities
        .keys()
        .filter_map(|p| p.strip_prefix("world/cams/"))
        .filter(|p| !p.contains('/'))
        .collect();
    let want: BTreeSet<String> = (0..VIEWS).map(|v| v.to_string()).collect();
    assert_eq!(
        cams,
        want.iter().map(String::as_str).collect::<BTreeSet<_>>()
    );
    for v in 0..VIEWS {
        let cam = format!("world/cams/{v}");
        for c in [
            "Transform3D:translation",
            "Transform3D:mat3x3",
            "Pinhole:image_from_camera",
            "Pinhole:resolution",
            "Pinhole:camera_xyz",
        ] {
            assert!(has(&entities, &cam, c), "{cam} lacks {c}: {entities:?}");
        }
        assert!(has(&entities, &format!("{cam}/image"), "Image:buffer"));
        assert!(has(&entities, &format!("{cam}/depth"), "DepthImage:buffer"));
        assert!(has(&entities, &format!("{cam}/depth"), "DepthImage:meter"));
        assert!(has(&entities, &format!("{cam}/confidence"), "Image:buffer"));

        // The pose is world from camera: its translation is the camera centre.
        let camera = awmvs_io::read_cam(
            &dir.join(format!("p/cams/{v:08}_cam.txt")),
            awmvs_io::CamFormat::Mvsnet,
        )
        .unwrap()
        .camera;
        let e = &entities[&cam];
        let near = |got: f32, want: f64, what: &str| {
            assert!(
                (f64::from(got) - want).abs() < 1e-4,
                "{cam} {what}: {got} vs {want}"
            );
        };
        // The pose is world from camera: rotation Rᵀ, translation the camera centre.
        let t: Vec<rerun::components::Translation3D> =
            values(e, rerun::Transform3D::descriptor_translation().component);
        let m: Vec<rerun::components::TransformMat3x3> =
            values(e, rerun::Transform3D::descriptor_mat3x3().component);
        assert_eq!((t.len(), m.len()), (1, 1), "{cam}");
        let c = camera.center();
        for (got, want) in [t[0].0.x(), t[0].0.y(), t[0].0.z()]
            .into_iter()
            .zip([c.x, c.y, c.z])
        {
            near(got, want, "centre");
        }
        let r = camera.extrinsic_rows();
        // Rᵀ[i][j] = R[j][i].
        for (j, row) in r.iter().take(3).enumerate() {
            for (i, &want) in row.iter().take(3).enumerate() {
                near(m[0].0.get(i, j), want, "rotation");
            }
        }
        // The pinhole: K with the principal point moved half a pixel (rerun puts pixel corners
        // at integers), and the depth map's resolution.
        let k = camera.k_rows();
        let p: Vec<rerun::components::PinholeProjection> =
            values(e, rerun::Pinhole::descriptor_image_from_camera().component);
        assert_eq!(p.len(), 1);
        for (i, j, shift) in [
            (0, 0, 0.0),
            (1, 1, 0.0),
            (0, 2, 0.5),
            (1, 2, 0.5),
            (2, 2, 0.0),
        ] {
            near(p[0].0.get(i, j), k[i][j] + shift, "K");
        }
        let depth = awmvs_io::read_depth_pfm(&dir.join(format!("p/depth/{v:08}.pfm"))).unwrap();
        let res: Vec<rerun::components::Resolution> =
            values(e, rerun::Pinhole::descriptor_resolution().component);
        assert_eq!(res.len(), 1);
        assert_eq!(
            (res[0].0.x(), res[0].0.y()),
            (depth.width() as f32, depth.height() as f32)
        );
        let xyz: Vec<rerun::components::ViewCoordinates> =
            values(e, rerun::Pinhole::descriptor_camera_xyz().component);
        assert_eq!(xyz, [rerun::components::ViewCoordinates::RDF]);
    }

    // The cloud: as many positions and colours as points.ply has vertices.
    let cloud = awmvs_io::read_ply(&dir.join("p/points.ply")).unwrap();
    assert!(cloud.len() > 100, "{} points", cloud.len());
    let points = &entities["world/points"];
    assert_eq!(
        count(points, rerun::Points3D::descriptor_positions().component),
        cloud.len()
    );
    assert_eq!(
        count(points, rerun::Points3D::descriptor_colors().component),
        cloud.len()
    );
    assert!(has(&entities, "config/predict", "TextDocument:text"));
    assert!(has(&entities, "config/fusion", "TextDocument:text"));

    // The stream header's magic (rerun's current RRD version) and the reported size.
    let bytes = std::fs::read(&rrd).unwrap();
    assert_eq!(&bytes[..4], b"RRF2", "rrd magic");
    assert!(
        t.contains(&format!("{:.1} MB", bytes.len() as f64 / 1e6)),
        "{t}"
    );
}

#[test]
fn viz_skips_missing_parts_with_warnings_and_logs_demo_folders_side_by_side() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    result_folder(dir);
    // A demo-like folder: network/ fused, plane_sweep/ predicted but not fused, scene/ skipped.
    std::fs::create_dir(dir.join("demo")).unwrap();
    std::fs::rename(dir.join("p"), dir.join("demo/network")).unwrap();
    predict(dir, "demo/plane_sweep", "plane-sweep");
    std::fs::remove_dir_all(dir.join("demo/plane_sweep/images")).unwrap();
    std::fs::rename(dir.join("s"), dir.join("demo/scene")).unwrap();
    std::fs::write(dir.join("demo/summary.txt"), "awmvs demo: test\n").unwrap();

    let o = awmvs(&["viz", "demo", "--rrd", "demo.rrd"], dir);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(
        t.contains("no fused cloud") && t.contains("awmvs fuse"),
        "{t}"
    );
    assert!(t.contains("no image in") && t.contains("images"), "{t}");
    let (entities, layout) = decode(&dir.join("demo.rrd"));
    // 3D; images of network/ only; depth and confidence of both; three configs (plane_sweep/
    // was not fused: no fusion.toml) and the summary.
    assert_eq!(
        layout_views(&layout),
        1 + 3 * VIEWS + 2 * VIEWS + 4,
        "{layout:?}"
    );
    for v in 0..VIEWS {
        assert!(has(
            &entities,
            &format!("world/network/cams/{v}/image"),
            "Image:buffer"
        ));
        assert!(has(
            &entities,
            &format!("world/plane_sweep/cams/{v}/depth"),
            "DepthImage:buffer"
        ));
        assert!(!entities.contains_key(&format!("world/plane_sweep/cams/{v}/image")));
    }
    assert!(has(&entities, "world/network/points", "Points3D:positions"));
    assert!(!entities.contains_key("world/plane_sweep/points"));
    assert!(
        !entities.keys().any(|p| p.contains("scene")),
        "{entities:?}"
    );
    assert!(has(&entities, "config/summary", "TextDocument:text"));
    assert!(has(&entities, "config/network/fusion", "TextDocument:text"));
}

#[test]
fn viz_errors_name_the_folder_and_what_was_expected() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    std::fs::create_dir_all(dir.join("empty/sub")).unwrap();
    let o = awmvs(&["viz", "empty", "--rrd", "x.rrd"], dir);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("nothing to show in empty")
            && err.contains("depth/%08d.pfm")
            && err.contains("points.ply"),
        "{err}"
    );
    let o = awmvs(&["viz", "missing", "--rrd", "x.rrd"], dir);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("missing is not a folder"), "{err}");
    // Nothing written, not even a temporary file.
    let names = |d: &Path| -> Vec<String> {
        let mut n: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        n.sort();
        n
    };
    assert_eq!(names(dir), ["empty"]);

    // A recording that cannot be written is an error naming it, and leaves no temporary file.
    std::fs::create_dir_all(dir.join("cams")).unwrap();
    std::fs::write(dir.join("points.ply"), "not a ply").unwrap();
    std::fs::create_dir(dir.join("taken.rrd")).unwrap();
    let o = awmvs(&["viz", ".", "--rrd", "taken.rrd"], dir);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("points.ply"), "{err}");
    assert_eq!(names(dir), ["cams", "empty", "points.ply", "taken.rrd"]);
    std::fs::remove_file(dir.join("points.ply")).unwrap();
    let cam = awmvs_io::format_cam(&awmvs_io::MvsCam {
        camera: awmvs_core::Camera::new(
            awmvs_core::camera::mat3_from_rows([
                [50.0, 0.0, 15.5],
                [0.0, 50.0, 11.5],
                [0.0, 0.0, 1.0],
            ]),
            awmvs_core::DMat3::IDENTITY,
            awmvs_core::DVec3::ZERO,
        )
        .unwrap(),
        depth: awmvs_io::DepthLine::MinMax { min: 1.0, max: 2.0 },
    });
    std::fs::write(dir.join("cams/00000000_cam.txt"), cam).unwrap();
    let o = awmvs(&["viz", ".", "--rrd", "taken.rrd"], dir);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("taken.rrd"), "{err}");
    assert_eq!(names(dir), ["cams", "empty", "taken.rrd"]);
    // The same camera alone is something to show: its pinhole gets the size its principal
    // point implies (32x24).
    let o = awmvs(&["viz", ".", "--rrd", "cam.rrd"], dir);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(
        t.contains("no depth map") && t.contains("no fused cloud"),
        "{t}"
    );
    let (entities, _) = decode(&dir.join("cam.rrd"));
    let res: Vec<rerun::components::Resolution> = values(
        &entities["world/cams/0"],
        rerun::Pinhole::descriptor_resolution().component,
    );
    assert_eq!((res[0].0.x(), res[0].0.y()), (32.0, 24.0));
}

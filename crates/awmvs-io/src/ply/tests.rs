use super::*;
use proptest::prelude::*;

const HAND_ASCII: &str = "ply\n\
format ascii 1.0\n\
comment made by hand\n\
obj_info nothing\n\
element vertex 3\n\
property float x\n\
property float y\n\
property float z\n\
property uchar red\n\
property uchar green\n\
property uchar blue\n\
property float quality\n\
element face 2\n\
property list uchar int vertex_indices\n\
property uchar flags\n\
end_header\n\
0 0 0 255 0 0 0.5\n\
1.5 -2 3e2 0 255 0 1.5\n\
0 1 0 0 0 255 2.5\n\
3 0 1 2 7\n\
4 0 1 2 0 9\n";

#[test]
fn hand_written_ascii_with_face_and_unknown_property() {
    let c = parse_ply(HAND_ASCII.as_bytes()).unwrap();
    assert_eq!(
        c.positions,
        vec![[0.0, 0.0, 0.0], [1.5, -2.0, 300.0], [0.0, 1.0, 0.0]]
    );
    assert_eq!(c.colors, Some(vec![[255, 0, 0], [0, 255, 0], [0, 0, 255]]));
    assert_eq!(c.normals, None);
    assert_eq!(
        c.scalars,
        vec![("quality".to_string(), vec![0.5, 1.5, 2.5])]
    );
    // CRLF line ends load too.
    let crlf = HAND_ASCII.replace('\n', "\r\n");
    assert_eq!(parse_ply(crlf.as_bytes()).unwrap(), c);
}

/// An Open3D/MeshLab-like binary file: a face element *before* the vertices, double
/// positions, float colours 0..1, an alpha and normals.
fn binary_file(big: bool) -> Vec<u8> {
    let order = if big {
        "binary_big_endian"
    } else {
        "binary_little_endian"
    };
    let mut f = format!(
        "ply\nformat {order} 1.0\nelement face 2\nproperty list uchar int vertex_indices\n\
         element vertex 2\nproperty double x\nproperty double y\nproperty double z\n\
         property float nx\nproperty float ny\nproperty float nz\n\
         property float red\nproperty float green\nproperty float blue\nproperty uchar alpha\n\
         element edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n"
    )
    .into_bytes();
    macro_rules! put {
        ($v:expr) => {
            if big {
                f.extend_from_slice(&$v.to_be_bytes())
            } else {
                f.extend_from_slice(&$v.to_le_bytes())
            }
        };
    }
    // Faces: a triangle and a quad.
    f.push(3);
    for i in [0i32, 1, 0] {
        put!(i);
    }
    f.push(4);
    for i in [1i32, 0, 1, 0] {
        put!(i);
    }
    for (p, n, c, a) in [
        (
            [0.25f64, -1.0, 2.0],
            [0.0f32, 0.0, 1.0],
            [1.0f32, 0.5, 0.0],
            200u8,
        ),
        ([1e-3, 5.0, -7.5], [1.0, 0.0, 0.0], [0.0, 1.0, 2.0], 17),
    ] {
        p.iter().for_each(|v| put!(v));
        n.iter().for_each(|v| put!(v));
        c.iter().for_each(|v| put!(v));
        f.push(a);
    }
    put!(0i32);
    put!(1i32);
    f
}

#[test]
fn binary_both_endians_with_faces_first_and_float_colours() {
    for big in [false, true] {
        let c = parse_ply(&binary_file(big)).unwrap();
        assert_eq!(c.positions, vec![[0.25, -1.0, 2.0], [1e-3, 5.0, -7.5]]);
        assert_eq!(c.normals, Some(vec![[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]));
        // 0.5·255 = 127.5 rounds to 128; 2.0 clamps to 255.
        assert_eq!(c.colors, Some(vec![[255, 128, 0], [0, 255, 255]]));
        assert_eq!(c.scalars, vec![("alpha".to_string(), vec![200.0, 17.0])]);
    }
}

#[test]
fn colmap_fused_layout_and_ushort_colours() {
    let mut f = b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\n\
        property float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\n\
        property ushort red\nproperty ushort green\nproperty ushort blue\nend_header\n"
        .to_vec();
    for v in [1.0f32, 2.0, 3.0, 0.0, 1.0, 0.0] {
        f.extend_from_slice(&v.to_le_bytes());
    }
    for v in [65535u16, 257 * 100, 0] {
        f.extend_from_slice(&v.to_le_bytes());
    }
    let c = parse_ply(&f).unwrap();
    assert_eq!(c.positions, vec![[1.0, 2.0, 3.0]]);
    assert_eq!(c.colors, Some(vec![[255, 100, 0]]));
    assert_eq!(c.normals, Some(vec![[0.0, 1.0, 0.0]]));
    assert!(c.scalars.is_empty());
}

#[test]
fn partial_colours_become_scalars() {
    let t = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
             property float z\nproperty uchar red\nend_header\n1 2 3 9\n";
    let c = parse_ply(t.as_bytes()).unwrap();
    assert_eq!(c.colors, None);
    assert_eq!(c.scalars, vec![("red".to_string(), vec![9.0])]);
}

#[test]
fn truncated_binary_is_an_error_naming_sizes() {
    let f = binary_file(false);
    // Cut inside the vertex data.
    let e = parse_ply(&f[..f.len() - 30]).unwrap_err();
    assert_eq!(e.line, None);
    assert!(e.message.starts_with("truncated data"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("cloud.ply");
    std::fs::write(&p, &f[..f.len() - 3]).unwrap();
    let e = read_ply(&p).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!("{}: truncated data", p.display())),
        "{e}"
    );
    assert!(
        e.contains("expected 8 bytes, found 5") || e.contains("found 5"),
        "{e}"
    );
    // A fixed-size vertex list that cannot fit: reported up front.
    let t =
        b"ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\nproperty float x\n\
        property float y\nproperty float z\nend_header\n\0\0\0\0";
    let e = parse_ply(t).unwrap_err();
    assert_eq!(
        e.message,
        "truncated data: element 'vertex' (1000000000000 items of at least 12 bytes) needs at least 12000000000000 bytes, found 4"
    );
}

#[test]
fn truncated_ascii_names_the_line() {
    let cut = &HAND_ASCII[..HAND_ASCII.find("0 1 0 0 0 255").unwrap() + 5];
    let e = parse_ply(cut.as_bytes()).unwrap_err();
    assert_eq!(e.line, Some(19), "{e}");
    assert_eq!(
        e.message,
        "truncated data: expected property 'red' of vertex 2, found the end of the file"
    );
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.ply");
    std::fs::write(&p, cut).unwrap();
    let e = read_ply(&p).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!("{}:19: truncated data", p.display())),
        "{e}"
    );
}

#[test]
fn header_and_value_errors() {
    let head = "ply\nformat ascii 1.0\nelement vertex 1\n";
    let cases: [(String, usize, &str); 9] = [
        ("plx\n".into(), 1, "expected 'ply'"),
        (
            "ply\nformat binary 1.0\n".into(),
            2,
            "expected format ascii",
        ),
        (
            "ply\nformat ascii 1.0\nproperty float x\n".into(),
            3,
            "before the first 'property'",
        ),
        (
            format!("{head}property half x\nend_header\n"),
            4,
            "expected a property type",
        ),
        (
            format!("{head}property float x\nproperty float y\nend_header\n1 2\n"),
            3,
            "no scalar property 'z'",
        ),
        (
            format!("{head}property float x\nproperty float x\n"),
            5,
            "declared twice",
        ),
        (
            "ply\nformat ascii 1.0\nelement face 0\nend_header\n".into(),
            4,
            "expected an element 'vertex'",
        ),
        (
            format!("{head}property float x\n"),
            5,
            "expected 'end_header'",
        ),
        (
            format!(
                "{head}property float x\nproperty float y\nproperty float z\nproperty uchar red\nend_header\n1 2 3 300\n"
            ),
            9,
            "expected a uchar (0..=255) for property 'red' of vertex 0, found '300'",
        ),
    ];
    for (text, line, needle) in cases {
        let e = parse_ply(text.as_bytes()).unwrap_err();
        assert_eq!(e.line, Some(line), "{text:?}: {e}");
        assert!(e.message.contains(needle), "{e} lacks {needle}");
    }
    let extra = format!(
        "{head}property float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4\n"
    );
    let e = parse_ply(extra.as_bytes()).unwrap_err();
    assert_eq!(e.line, Some(9));
    assert!(e.message.contains("expected the end of the file"), "{e}");
}

#[test]
fn encoder_header_is_what_viewers_expect() {
    let cloud = PointCloud {
        positions: vec![[1.0, 2.0, 3.0]],
        colors: Some(vec![[1, 2, 3]]),
        normals: Some(vec![[0.0, 0.0, 1.0]]),
        scalars: vec![("confidence".into(), vec![0.75])],
    };
    let bytes = encode_ply(&cloud, PlyFormat::BinaryLittleEndian);
    let head = "ply\nformat binary_little_endian 1.0\ncomment written by awmvs\nelement vertex 1\n\
        property float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\n\
        property float nz\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n\
        property float confidence\nend_header\n";
    assert!(bytes.starts_with(head.as_bytes()));
    assert_eq!(bytes.len(), head.len() + 12 + 12 + 3 + 4);
    let ascii = String::from_utf8(encode_ply(&cloud, PlyFormat::Ascii)).unwrap();
    assert!(
        ascii.ends_with("end_header\n1 2 3 0 0 1 1 2 3 0.75\n"),
        "{ascii}"
    );
}

#[test]
fn encoder_pads_and_renames_but_writer_refuses() {
    let cloud = PointCloud {
        positions: vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]],
        colors: Some(vec![[9, 9, 9]]),
        normals: None,
        scalars: vec![
            ("x".into(), vec![1.0, 2.0]),
            ("my conf".into(), vec![3.0, 4.0]),
        ],
    };
    let back = parse_ply(&encode_ply(&cloud, PlyFormat::Ascii)).unwrap();
    assert_eq!(back.colors, Some(vec![[9, 9, 9], [0, 0, 0]]));
    assert_eq!(
        back.scalars,
        vec![
            ("x_2".to_string(), vec![1.0, 2.0]),
            ("my_conf".to_string(), vec![3.0, 4.0])
        ]
    );
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.ply");
    let e = write_ply(&p, &cloud, PlyFormat::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("1 colours for 2 points"), "{e}");
    assert!(!p.exists());
}

fn cloud() -> impl Strategy<Value = PointCloud> {
    let f = || any::<f32>().prop_filter("finite", |v| v.is_finite());
    (0usize..20, any::<bool>(), any::<bool>(), 0usize..3).prop_flat_map(
        move |(n, has_c, has_n, ns)| {
            (
                prop::collection::vec([f(), f(), f()], n),
                prop::collection::vec(any::<[u8; 3]>(), n),
                prop::collection::vec([f(), f(), f()], n),
                prop::collection::vec(prop::collection::vec(any::<f32>(), n), ns),
            )
                .prop_map(move |(positions, colors, normals, scalars)| PointCloud {
                    positions,
                    colors: has_c.then_some(colors),
                    normals: has_n.then_some(normals),
                    scalars: scalars
                        .into_iter()
                        .enumerate()
                        .map(|(i, v)| (format!("s{i}"), v))
                        .collect(),
                })
        },
    )
}

/// Bit patterns, with every NaN made canonical (ascii "NaN" carries no payload).
fn bits(c: &PointCloud) -> Vec<u32> {
    let b = |x: &f32| {
        if x.is_nan() {
            f32::NAN.to_bits()
        } else {
            x.to_bits()
        }
    };
    let mut v: Vec<u32> = c.positions.iter().flatten().map(b).collect();
    if let Some(n) = &c.normals {
        v.extend(n.iter().flatten().map(b));
    }
    for (_, s) in &c.scalars {
        v.extend(s.iter().map(b));
    }
    v
}

proptest! {
    #[test]
    fn round_trip_is_bit_exact(c in cloud(), ascii: bool) {
        let format = if ascii { PlyFormat::Ascii } else { PlyFormat::BinaryLittleEndian };
        let back = parse_ply(&encode_ply(&c, format)).unwrap();
        prop_assert_eq!(bits(&back), bits(&c));
        prop_assert_eq!(&back.colors, &c.colors);
        prop_assert_eq!(back.normals.is_some(), c.normals.is_some());
        let names = |c: &PointCloud| c.scalars.iter().map(|s| s.0.clone()).collect::<Vec<_>>();
        prop_assert_eq!(names(&back), names(&c));
    }

    #[test]
    fn garbage_never_panics(tail in prop::collection::vec(any::<u8>(), 0..80), which in 0usize..3) {
        let head: &[u8] = match which {
            0 => b"",
            1 => b"ply\nformat binary_big_endian 1.0\nelement face 3\nproperty list char int v\nelement vertex 2\nproperty double x\nproperty float y\nproperty uchar z\nend_header\n",
            _ => b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty list uchar float w\nend_header\n",
        };
        let _ = parse_ply(&[head, &tail].concat());
    }
}

#[test]
fn file_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("out/fused.ply");
    let c = PointCloud {
        positions: vec![[0.5, 1.0, -2.0]],
        colors: Some(vec![[10, 20, 30]]),
        normals: None,
        scalars: vec![],
    };
    write_ply(&p, &c, PlyFormat::BinaryLittleEndian).unwrap();
    assert_eq!(read_ply(&p).unwrap(), c);
}

#[test]
fn alias_names_are_reserved() {
    // A scalar called `r` would come back as (part of) a colour: check refuses it and the
    // encoder renames it.
    let cloud = PointCloud {
        positions: vec![[0.0; 3]],
        colors: None,
        normals: None,
        scalars: vec![
            ("r".into(), vec![1.0]),
            ("g".into(), vec![2.0]),
            ("b".into(), vec![3.0]),
        ],
    };
    assert!(cloud.check().unwrap_err().contains("clashes"));
    let back = parse_ply(&encode_ply(&cloud, PlyFormat::Ascii)).unwrap();
    assert_eq!(back.colors, None);
    let names: Vec<&str> = back.scalars.iter().map(|s| s.0.as_str()).collect();
    assert_eq!(names, ["r_2", "g_2", "b_2"]);
}

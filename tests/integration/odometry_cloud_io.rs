//! Cloud readers: PLY (ascii, binary little endian, extra and list properties, float and double),
//! PCD (ascii, binary) and `x y z` text, and the errors they give, each naming file, line and field.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use orchard_nav::odometry::cloud_io::{CloudReadErrorKind, parse_cloud, parse_pcd, parse_ply, parse_xyz};
use orchard_nav::odometry::files::read_cloud;
use std::path::Path;

const PTS: [[f64; 3]; 3] = [[1.5, -2.25, 0.125], [0.0, 3.0, -1.0], [100.25, 7.5, 2.0]];

fn binary_ply(double: bool, with_list: bool) -> Vec<u8> {
    let t = if double { "double" } else { "float" };
    let mut b = format!(
        "ply\nformat binary_little_endian 1.0\ncomment test\nelement vertex 3\nproperty uchar ring\n\
         property {t} x\nproperty {t} y\n{}property {t} z\nproperty ushort intensity\nelement face 1\n\
         property list uchar int vertex_indices\nend_header\n",
        if with_list { "property list uchar uint extra\n" } else { "" }
    )
    .into_bytes();
    for (i, p) in PTS.iter().enumerate() {
        b.push(i as u8);
        for (a, c) in p.iter().enumerate() {
            if double {
                b.extend_from_slice(&c.to_le_bytes());
            } else {
                b.extend_from_slice(&(*c as f32).to_le_bytes());
            }
            if a == 1 && with_list {
                b.push(i as u8); // a list of i items
                for k in 0..i {
                    b.extend_from_slice(&(k as u32).to_le_bytes());
                }
            }
        }
        b.extend_from_slice(&7u16.to_le_bytes());
    }
    b.extend_from_slice(&[3, 0, 0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0]);
    b
}

#[test]
fn binary_ply_with_any_properties_reads_x_y_z() {
    for (double, list) in [(false, false), (true, false), (false, true), (true, true)] {
        assert_eq!(parse_ply(&binary_ply(double, list), "t.ply").unwrap(), PTS, "double {double} list {list}");
    }
}

#[test]
fn ascii_ply_reads_x_y_z_after_other_elements() {
    let text = "ply\nformat ascii 1.0\nelement camera 1\nproperty float fov\nelement vertex 3\nproperty int id\n\
                property float x\nproperty float y\nproperty double z\nend_header\n60\n\
                0 1.5 -2.25 0.125\n1 0 3 -1\n2 100.25 7.5 2\n";
    assert_eq!(parse_cloud(text.as_bytes(), "t.ply").unwrap(), PTS);
}

#[test]
fn the_real_fixture_reads_every_vertex() {
    let pts = read_cloud(&Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/hdl32-small-gicp/target.ply")).unwrap();
    assert_eq!(pts.len(), 69_088);
    assert!(pts.iter().all(|p| p.iter().all(|c| c.is_finite() && c.abs() < 100.0)));
}

#[test]
fn pcd_ascii_and_binary_read_x_y_z() {
    let header = |data: &str| {
        format!(
            "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS intensity x y z rgb\nSIZE 1 4 4 8 4\n\
             TYPE U F F F F\nCOUNT 1 1 1 1 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA {data}\n"
        )
    };
    let mut ascii = header("ascii");
    for p in PTS {
        ascii += &format!("9 {} {} {} 0\n", p[0], p[1], p[2]);
    }
    assert_eq!(parse_cloud(ascii.as_bytes(), "a.pcd").unwrap(), PTS);
    let mut bin = header("binary").into_bytes();
    for p in PTS {
        bin.push(9);
        bin.extend_from_slice(&(p[0] as f32).to_le_bytes());
        bin.extend_from_slice(&(p[1] as f32).to_le_bytes());
        bin.extend_from_slice(&p[2].to_le_bytes());
        bin.extend_from_slice(&0f32.to_le_bytes());
    }
    assert_eq!(parse_pcd(&bin, "b.pcd").unwrap(), PTS);
    let compressed = header("binary_compressed");
    let e = parse_pcd(compressed.as_bytes(), "c.pcd").unwrap_err();
    assert!(matches!(e.kind, CloudReadErrorKind::Unsupported(_)), "{e}");
    assert_eq!(e.to_string(), "c.pcd:11: unsupported: PCD DATA binary_compressed");
}

#[test]
fn xyz_text_reads_rows_with_extra_columns_and_comments() {
    let text = "# x y z intensity\n1.5 -2.25 0.125 7\n\n0,3,-1\n100.25\t7.5 2\n";
    assert_eq!(parse_xyz(text.as_bytes(), "p.txt").unwrap(), PTS);
}

#[test]
fn errors_name_file_line_and_field() {
    let cases: &[(&[u8], &str)] = &[
        (b"1 2 3\n4 five 6\n", "p.txt:2: field `y`: `five` is not a number"),
        (b"1 2 3\n4 5\n", "p.txt:2: field `z`: missing"),
        (
            b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n1 2 zz\n",
            "p.txt:9: field `z`: `zz` is not a number",
        ),
        (
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
            "p.txt: field `z`: missing (x, y and z are needed)",
        ),
        (
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty int x\nproperty float y\nproperty float z\nend_header\n1 2 3\n",
            "p.txt: field `x`: has type I32, expected float or double",
        ),
        (
            b"ply\nformat binary_big_endian 1.0\nelement vertex 1\nproperty float x\nend_header\n",
            "p.txt:2: unsupported: binary_big_endian PLY",
        ),
        (b"ply\nformat ascii 1.0\nelement vertex many\n", "p.txt:4: bad header: ends before the end of the header"),
        (b"ply\nformat ascii 1.0\nelement vertex many\nend_header\n", "p.txt:3: bad header: element count `many`"),
        (
            b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 2\nTYPE F F I\nCOUNT 1 1 1\nPOINTS 1\nDATA ascii\n1 2 3\n",
            "p.txt: field `z`: has TYPE I SIZE 2, expected F 4 or F 8",
        ),
        (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 2\nDATA ascii\n1 2 3\n4 5\n", "p.txt:8: field `z`"),
    ];
    for (bytes, expected) in cases {
        let msg = parse_cloud(bytes, "p.txt").unwrap_err().to_string();
        assert!(msg.starts_with(expected), "`{msg}` should start with `{expected}`");
    }
    // truncated binary data
    let mut b = binary_ply(false, false);
    b.truncate(b.len() - 20);
    let e = parse_ply(&b, "t.ply").unwrap_err();
    assert!(matches!(e.kind, CloudReadErrorKind::Truncated { .. }), "{e}");
    let e = read_cloud(Path::new("no/such.ply")).unwrap_err();
    assert!(e.to_string().starts_with("no/such.ply: cannot read:"), "{e}");
}

#[test]
fn arbitrary_bytes_never_panic() {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let good = binary_ply(true, true);
    for _ in 0..2000 {
        let mut b = good.clone();
        let n = rng.random_range(0..b.len());
        b.truncate(n);
        if !b.is_empty() {
            let i = rng.random_range(0..b.len());
            b[i] = rng.random();
        }
        let _ = parse_cloud(&b, "f.ply");
    }
}

//! Volume readers: real scans, independent fixtures, every format's variants, and bad files.
#![allow(clippy::unwrap_used)]

use std::io::Write;
use std::path::{Path, PathBuf};

use raysplit::{Volume, VolumeData};
use raysplit_io::{load_volume, IoError};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("raysplit-io-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn values(v: &Volume) -> Vec<f64> {
    let (nx, ny, nz) = (v.dims()[0], v.dims()[1], v.dims()[2]);
    let mut out = Vec::with_capacity(nx * ny * nz);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                out.push(v.value(i, j, k));
            }
        }
    }
    out
}

fn gz(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

fn err(path: &Path) -> String {
    match load_volume(path, None, None) {
        Ok(v) => panic!("{} loaded as {v:?}", path.display()),
        Err(e) => e.to_string(),
    }
}

fn shared(name: &str) -> Option<PathBuf> {
    raysplit_testing::data_file(name)
}

#[test]
fn real_ct_head_nrrd() {
    let Some(p) = shared("ct-head.nrrd") else { return };
    let v = load_volume(&p, None, None).unwrap();
    assert_eq!(v.shape(), [108, 256, 256]);
    assert_eq!(v.dtype(), raysplit::DType::I16);
    assert_eq!(v.spacing(), [0.9570312, 0.9570312, 1.5]);
    assert_eq!(v.value_range(), (-1024.0, 2986.0));
    // LPS with identity directions: x and y reversed into RAS, the box moved to the negated far
    // corner (DESIGN §2); the header's origin is (0, 0, 0).
    let far = 255.0 * 0.9570312;
    assert_eq!(v.origin(), [-far, -far, 0.0]);
    // The committed crop (written by pynrrd; file x 96–159, y 80–143) is the same data: after
    // both are reversed the crop starts at x 256 − 160 = 96, y 256 − 144 = 112.
    let crop = load_volume(&root().join("tests/fixtures/ct-head-crop.nrrd"), None, None).unwrap();
    for (i, j, k) in [(0, 0, 0), (10, 20, 5), (63, 63, 31), (31, 2, 17)] {
        assert_eq!(crop.value(i, j, k), v.value(96 + i, 112 + j, 40 + k));
    }
}

#[test]
fn real_mri_nifti() {
    let Some(p) = shared("mri-colin27-1mm.nii.gz") else { return };
    let v = load_volume(&p, None, None).unwrap();
    assert_eq!(v.shape(), [181, 217, 181]);
    assert_eq!(v.dtype(), raysplit::DType::U8);
    assert_eq!(v.spacing(), [1.0; 3]);
    assert_eq!(v.origin(), [-90.0, -125.0, -71.0]);
    let crop = load_volume(&root().join("tests/fixtures/mri-colin27-crop.nii.gz"), None, None).unwrap();
    for (i, j, k) in [(0, 0, 0), (3, 7, 11), (31, 31, 31)] {
        assert_eq!(crop.value(i, j, k), v.value(70 + i, 90 + j, 80 + k));
    }
    let Some(p) = shared("mri-colin27-0.5mm.nii.gz") else { return };
    let v = load_volume(&p, None, None).unwrap();
    assert_eq!(v.shape(), [316, 370, 301]);
    assert_eq!(v.spacing(), [0.5; 3]);
}

#[test]
fn fixtures_match_independent_statistics() {
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root().join("tests/fixtures/expected.json")).unwrap()).unwrap();
    let ct = load_volume(&root().join("tests/fixtures/ct-head-crop.nrrd"), None, None).unwrap();
    let e = &expected["ct-head-crop.nrrd"];
    let vals = values(&ct);
    assert_eq!(
        ct.shape().to_vec(),
        e["shape_zyx"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as usize).collect::<Vec<_>>()
    );
    assert_eq!(vals.iter().sum::<f64>(), e["sum"].as_f64().unwrap());
    assert_eq!(ct.value_range(), (e["min"].as_f64().unwrap(), e["max"].as_f64().unwrap()));
    // expected.json indexes the file (LPS, 64 × 64 voxels in x and y); our array is RAS.
    assert_eq!(ct.value(63 - 10, 63 - 20, 5), e["value_xyz_10_20_5"].as_f64().unwrap());
    let mri = load_volume(&root().join("tests/fixtures/mri-colin27-crop.nii.gz"), None, None).unwrap();
    let e = &expected["mri-colin27-crop.nii.gz"];
    assert_eq!(values(&mri).iter().sum::<f64>(), e["sum"].as_f64().unwrap());
    assert_eq!(mri.value(3, 7, 11), e["value_ijk_3_7_11"].as_f64().unwrap());
    let o: Vec<f64> = e["origin"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert_eq!(mri.origin().to_vec(), o);
}

fn sample_volume(dtype: &str) -> Volume {
    let n = 3 * 4 * 5;
    let data: VolumeData = match dtype {
        "u8" => (0..n).map(|i| (i * 4) as u8).collect::<Vec<_>>().into(),
        "u16" => (0..n).map(|i| (i * 1000) as u16).collect::<Vec<_>>().into(),
        "i16" => (0..n).map(|i| (i as i16 - 30) * 100).collect::<Vec<_>>().into(),
        "f32" => (0..n).map(|i| i as f32 * 0.25 - 3.0).collect::<Vec<_>>().into(),
        _ => (0..n).map(|i| i as f64 * 1e-3 - 1.0).collect::<Vec<_>>().into(),
    };
    Volume::new(data, [5, 4, 3], [0.5, 1.0, 2.5], [1.0, -2.0, 3.0]).unwrap()
}

#[test]
fn nrrd_and_npy_round_trip_every_dtype() {
    for dt in ["u8", "u16", "i16", "f32", "f64"] {
        let v = sample_volume(dt);
        for name in [format!("rt-{dt}.nrrd"), format!("rt-{dt}.npy")] {
            let p = tmp(&name);
            raysplit_io::scene::save_volume(&p, &v, false).unwrap();
            let w = load_volume(&p, None, None).unwrap();
            assert_eq!(w.dtype(), v.dtype(), "{name}");
            assert_eq!(w.dims(), v.dims());
            assert_eq!(values(&w), values(&v));
            if name.ends_with(".nrrd") {
                assert_eq!((w.spacing(), w.origin()), (v.spacing(), v.origin()));
            }
        }
        let raw = tmp(&format!("raw-{dt}.nrrd"));
        raysplit_io::nrrd::write(&raw, &v, false, false).unwrap();
        assert_eq!(values(&load_volume(&raw, None, None).unwrap()), values(&v));
    }
}

#[test]
fn npy_header_with_double_quotes() {
    // The header is any Python dict literal; numpy writes single quotes, other writers may not.
    let mut h = r#"{"descr": "<u2", "fortran_order": False, "shape": (2, 2, 3), }"#.to_string();
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(h.len() as u16).to_le_bytes());
    bytes.extend_from_slice(h.as_bytes());
    for i in 0..12u16 {
        bytes.extend_from_slice(&(i * 7).to_le_bytes());
    }
    let p = tmp("double-quoted.npy");
    std::fs::write(&p, &bytes).unwrap();
    let v = load_volume(&p, None, None).unwrap();
    assert_eq!((v.dims(), v.dtype().name()), ([3, 2, 2], "uint16"));
    assert_eq!(values(&v), (0..12).map(|i| f64::from(i * 7)).collect::<Vec<_>>());
}

fn nrrd_bytes(header: &str, data: &[u8]) -> Vec<u8> {
    let mut b = header.as_bytes().to_vec();
    b.extend_from_slice(data);
    b
}

#[test]
fn nrrd_header_variants() {
    let be: Vec<u8> = (0u16..8).flat_map(|v| (v * 300).to_be_bytes()).collect();
    let le: Vec<u8> = (0u16..8).flat_map(|v| (v * 300).to_le_bytes()).collect();
    let want: Vec<f64> = (0..8).map(|v| f64::from(v * 300)).collect();
    let cases: Vec<(&str, String, Vec<u8>)> = vec![
        ("alias", "NRRD0001\ntype: unsigned short\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n\n".into(), le.clone()),
        ("big", "NRRD0004\ntype: uint16_t\ndimension: 3\nsizes: 2 2 2\nendian: big\nencoding: raw\n\n".into(), be.clone()),
        (
            "comments and unknown fields",
            "NRRD0005\n# a comment\ntype: ushort\ndimension: 3\nsizes: 2 2 2\nkinds: domain domain domain\nfoo:=bar\ncontent: x\nspacings: 2 3 4\nencoding: gz\n\n".into(),
            gz(&le),
        ),
        ("ascii", "NRRD0004\ntype: unsigned short int\ndimension: 3\nsizes: 2 2 2\nencoding: ascii\n\n".into(),
            want.iter().map(|v| format!("{v}\n")).collect::<String>().into_bytes()),
        (
            "negative directions",
            "NRRD0004\ntype: uint16\ndimension: 3\nsizes: 2 2 2\nspace: RAS\nspace directions: (-2,0,0) (0,3,0) (0,0,-4)\nspace origin: (10,20,30)\nencoding: raw\n\n".into(),
            le.clone(),
        ),
    ];
    for (name, h, d) in cases {
        let p = tmp(&format!("var-{}.nrrd", name.replace(' ', "-")));
        std::fs::write(&p, nrrd_bytes(&h, &d)).unwrap();
        let v = load_volume(&p, None, None).unwrap_or_else(|e| panic!("{name}: {e}"));
        if name == "negative directions" {
            // x and z run backwards: reversed, the origin moved to their far voxels.
            assert_eq!((v.spacing(), v.origin()), ([2.0, 3.0, 4.0], [8.0, 20.0, 26.0]));
            for (x, y, z) in [(0, 0, 0), (1, 0, 0), (0, 1, 1), (1, 1, 0)] {
                assert_eq!(v.value(x, y, z), want[(1 - x) + 2 * y + 4 * (1 - z)], "{name} at {x} {y} {z}");
            }
            continue;
        }
        assert_eq!(values(&v), want, "{name}");
        if name == "comments and unknown fields" {
            assert_eq!(v.spacing(), [2.0, 3.0, 4.0]);
        }
    }
    // Signed and wide types convert losslessly.
    let p = tmp("int8.nrrd");
    std::fs::write(
        &p,
        nrrd_bytes(
            "NRRD0004\ntype: signed char\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n\n",
            &[0x80, 0xff, 0, 1, 2, 3, 4, 0x7f],
        ),
    )
    .unwrap();
    let v = load_volume(&p, None, None).unwrap();
    assert_eq!(v.dtype(), raysplit::DType::I16);
    assert_eq!(values(&v), vec![-128.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 127.0]);
    let p = tmp("int32.nrrd");
    let d: Vec<u8> = [-70000i32, 1, 2, 3, 4, 5, 6, 70000].iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&p, nrrd_bytes("NRRD0004\ntype: int\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n\n", &d)).unwrap();
    assert_eq!(values(&load_volume(&p, None, None).unwrap())[7], 70000.0);
}

#[test]
fn nrrd_detached() {
    let le: Vec<u8> = (0u16..8).flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(tmp("det.raw"), [b"skip this line\n".as_slice(), &[9, 9, 9], &le].concat()).unwrap();
    let h = tmp("det.nhdr");
    std::fs::write(&h, "NRRD0004\ntype: uint16\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: det.raw\nline skip: 1\nbyte skip: 3\n\n").unwrap();
    assert_eq!(values(&load_volume(&h, None, None).unwrap()), (0..8).map(f64::from).collect::<Vec<_>>());
    std::fs::write(tmp("det2.raw"), [&[1u8, 2, 3, 4, 5][..], &le].concat()).unwrap();
    let h2 = tmp("det2.nhdr");
    std::fs::write(
        &h2,
        "NRRD0004\ntype: uint16\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndatafile: det2.raw\nbyte skip: -1\n\n",
    )
    .unwrap();
    assert_eq!(values(&load_volume(&h2, None, None).unwrap())[7], 7.0);
    let h3 = tmp("det3.nhdr");
    std::fs::write(
        &h3,
        "NRRD0004\ntype: uint16\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: missing.raw\n\n",
    )
    .unwrap();
    let e = err(&h3);
    assert!(e.contains("data file") && e.contains("missing.raw"), "{e}");
    // A data file too short, or not what its encoding says: the error names the header the
    // user opened, then the data file (`sizes_mismatch.nhdr → water.raw: …`).
    std::fs::write(tmp("water.raw"), &le[..10]).unwrap();
    let h4 = tmp("sizes_mismatch.nhdr");
    std::fs::write(&h4, "NRRD0004\ntype: uint16\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: water.raw\n\n")
        .unwrap();
    let e = err(&h4);
    assert!(e.contains("sizes_mismatch.nhdr → ") && e.contains("water.raw: ") && e.contains("truncated"), "{e}");
    let h5 = tmp("gz_mismatch.nhdr");
    std::fs::write(&h5, "NRRD0004\ntype: uint16\ndimension: 3\nsizes: 2 2 2\nencoding: gzip\ndata file: water.raw\n\n")
        .unwrap();
    let e = err(&h5);
    assert!(e.contains("gz_mismatch.nhdr → ") && e.contains("water.raw"), "{e}");
}

#[test]
fn nrrd_bzip2_attached_and_detached() {
    // bzip2 (`bzip2` / `bz2`), as teem and pynrrd write it; also concatenated streams.
    let bz = |bytes: &[u8]| {
        let mut e = bzip2::write::BzEncoder::new(Vec::new(), bzip2::Compression::fast());
        e.write_all(bytes).unwrap();
        e.finish().unwrap()
    };
    let vals: Vec<f32> = (0..60).map(|i| i as f32 * 0.5 - 3.0).collect();
    let le: Vec<u8> = vals.iter().flat_map(|v| v.to_le_bytes()).collect();
    let want: Vec<f64> = vals.iter().map(|&v| f64::from(v)).collect();
    for enc in ["bzip2", "bz2"] {
        let p = tmp(&format!("var-{enc}.nrrd"));
        let h = format!("NRRD0004\ntype: float\ndimension: 3\nsizes: 5 4 3\nencoding: {enc}\n\n");
        std::fs::write(&p, nrrd_bytes(&h, &bz(&le))).unwrap();
        assert_eq!(values(&load_volume(&p, None, None).unwrap()), want, "{enc}");
    }
    let two = [bz(&le[..100]), bz(&le[100..])].concat();
    std::fs::write(tmp("bz-data.raw.bz2"), two).unwrap();
    let h = tmp("bz-detached.nhdr");
    std::fs::write(
        &h,
        "NRRD0004\ntype: float\ndimension: 3\nsizes: 5 4 3\nencoding: bzip2\ndata file: bz-data.raw.bz2\n\n",
    )
    .unwrap();
    assert_eq!(values(&load_volume(&h, None, None).unwrap()), want);
    // Truncated: an error naming the header and the data file.
    std::fs::write(tmp("bz-data.raw.bz2"), &bz(&le)[..30]).unwrap();
    let e = err(&h);
    assert!(e.contains("bz-detached.nhdr → ") && e.contains("bz-data.raw.bz2"), "{e}");
}

/// A NIfTI-1 header written field by field from the specification.
fn nifti1(dims: [i16; 3], datatype: i16, bitpix: i16, pixdim: [f32; 3], slope: f32, inter: f32, big: bool) -> Vec<u8> {
    let mut h = vec![0u8; 352];
    let put16 = |h: &mut Vec<u8>, o: usize, v: i16| {
        h[o..o + 2].copy_from_slice(&if big { v.to_be_bytes() } else { v.to_le_bytes() })
    };
    let put32 = |h: &mut Vec<u8>, o: usize, v: f32| {
        h[o..o + 4].copy_from_slice(&if big { v.to_be_bytes() } else { v.to_le_bytes() })
    };
    h[0..4].copy_from_slice(&if big { 348i32.to_be_bytes() } else { 348i32.to_le_bytes() });
    for (i, v) in [3, dims[0], dims[1], dims[2], 1, 1, 1, 1].iter().enumerate() {
        put16(&mut h, 40 + 2 * i, *v);
    }
    put16(&mut h, 70, datatype);
    put16(&mut h, 72, bitpix);
    for (i, v) in [1.0, pixdim[0], pixdim[1], pixdim[2]].iter().enumerate() {
        put32(&mut h, 76 + 4 * i, *v);
    }
    put32(&mut h, 108, 352.0);
    put32(&mut h, 112, slope);
    put32(&mut h, 116, inter);
    put16(&mut h, 252, 1); // qform_code
    put32(&mut h, 268, -5.0);
    put32(&mut h, 272, 6.0);
    put32(&mut h, 276, 7.0);
    h[344..348].copy_from_slice(b"n+1\0");
    h
}

#[test]
fn nifti_variants() {
    // i16 data, i fastest, shape (I, J, K) = (4, 3, 2) → volume dims [4, 3, 2].
    let vals: Vec<i16> = (0..24).map(|i| i * 10 - 50).collect();
    let le: Vec<u8> = vals.iter().flat_map(|v| v.to_le_bytes()).collect();
    let be: Vec<u8> = vals.iter().flat_map(|v| v.to_be_bytes()).collect();
    let f = tmp("a.nii");
    std::fs::write(&f, [nifti1([4, 3, 2], 4, 16, [0.5, 2.0, 3.0], 0.0, 0.0, false), le.clone()].concat()).unwrap();
    let v = load_volume(&f, None, None).unwrap();
    assert_eq!((v.dims(), v.shape()), ([4, 3, 2], [2, 3, 4]));
    assert_eq!((v.spacing(), v.origin()), ([0.5, 2.0, 3.0], [-5.0, 6.0, 7.0]));
    assert_eq!(v.dtype(), raysplit::DType::I16);
    assert_eq!(values(&v), vals.iter().map(|&x| f64::from(x)).collect::<Vec<_>>());
    // Big-endian, gzip.
    let f = tmp("b.nii.gz");
    std::fs::write(&f, gz(&[nifti1([4, 3, 2], 4, 16, [1.0; 3], 1.0, 0.0, true), be].concat())).unwrap();
    assert_eq!(values(&load_volume(&f, None, None).unwrap()), values(&v));
    // Scaling applied: slope 0.5, intercept 1 → float32.
    let f = tmp("c.nii");
    std::fs::write(&f, [nifti1([4, 3, 2], 4, 16, [1.0; 3], 0.5, 1.0, false), le.clone()].concat()).unwrap();
    let s = load_volume(&f, None, None).unwrap();
    assert_eq!(s.dtype(), raysplit::DType::F32);
    assert_eq!(values(&s), vals.iter().map(|&x| f64::from(x) * 0.5 + 1.0).collect::<Vec<_>>());
    // Two-file pair.
    let mut h = nifti1([4, 3, 2], 4, 16, [1.0; 3], 0.0, 0.0, false);
    h[344..348].copy_from_slice(b"ni1\0");
    h[108..112].copy_from_slice(&0f32.to_le_bytes());
    std::fs::write(tmp("pair.hdr"), &h[..348]).unwrap();
    std::fs::write(tmp("pair.img"), &le).unwrap();
    assert_eq!(values(&load_volume(&tmp("pair.hdr"), None, None).unwrap()), values(&v));
    // A short image file: named after the header the user opened.
    std::fs::write(tmp("pair.img"), &le[..7]).unwrap();
    let e = err(&tmp("pair.hdr"));
    assert!(e.contains("pair.hdr → ") && e.contains("pair.img: ") && e.contains("truncated"), "{e}");
    std::fs::remove_file(tmp("pair.img")).unwrap();
    assert!(err(&tmp("pair.hdr")).contains("missing"));
}

#[test]
fn nifti2() {
    let mut h = vec![0u8; 544];
    h[0..4].copy_from_slice(&540i32.to_le_bytes());
    h[4..12].copy_from_slice(b"n+2\0\r\n\x1a\n");
    h[12..14].copy_from_slice(&512i16.to_le_bytes()); // uint16
    h[14..16].copy_from_slice(&16i16.to_le_bytes());
    for (i, v) in [3i64, 2, 2, 2, 1, 1, 1, 1].iter().enumerate() {
        h[16 + 8 * i..24 + 8 * i].copy_from_slice(&v.to_le_bytes());
    }
    for (i, v) in [1.0f64, 0.25, 0.5, 0.75].iter().enumerate() {
        h[104 + 8 * i..112 + 8 * i].copy_from_slice(&v.to_le_bytes());
    }
    h[168..176].copy_from_slice(&544i64.to_le_bytes());
    h[348..352].copy_from_slice(&2i32.to_le_bytes()); // sform_code
                                                      // srow_x/y/z: the pixdim diagonal and the translation.
    h[400..408].copy_from_slice(&0.25f64.to_le_bytes());
    h[440..448].copy_from_slice(&0.5f64.to_le_bytes());
    h[480..488].copy_from_slice(&0.75f64.to_le_bytes());
    h[424..432].copy_from_slice(&11f64.to_le_bytes());
    h[456..464].copy_from_slice(&12f64.to_le_bytes());
    h[488..496].copy_from_slice(&13f64.to_le_bytes());
    let d: Vec<u8> = (0u16..8).flat_map(|v| (v + 100).to_le_bytes()).collect();
    let f = tmp("n2.nii");
    std::fs::write(&f, [h, d].concat()).unwrap();
    let v = load_volume(&f, None, None).unwrap();
    assert_eq!((v.spacing(), v.origin()), ([0.25, 0.5, 0.75], [11.0, 12.0, 13.0]));
    assert_eq!(values(&v), (100..108).map(f64::from).collect::<Vec<_>>());
}

#[test]
fn cvol_dat_and_raw_json() {
    let mut h = b"cvol".to_vec();
    for n in [3u64, 2, 2] {
        h.extend_from_slice(&n.to_le_bytes());
    }
    for s in [0.5f64, 1.0, 2.0] {
        h.extend_from_slice(&s.to_le_bytes());
    }
    h.extend_from_slice(&2i32.to_le_bytes());
    h.extend_from_slice(&[0u8; 8]);
    assert_eq!(h.len(), 64);
    let d: Vec<u8> = (0..12).flat_map(|i| (i as f32 / 2.0).to_le_bytes()).collect();
    std::fs::write(tmp("v.cvol"), [h.clone(), d.clone()].concat()).unwrap();
    let v = load_volume(&tmp("v.cvol"), None, None).unwrap();
    assert_eq!((v.dims(), v.spacing(), v.dtype()), ([3, 2, 2], [0.5, 1.0, 2.0], raysplit::DType::F32));
    assert_eq!(values(&v)[11], 5.5);
    std::fs::write(tmp("v-short.cvol"), [h.clone(), d[..40].to_vec()].concat()).unwrap();
    assert!(err(&tmp("v-short.cvol")).contains("truncated"));

    std::fs::write(tmp("d.raw"), (0u16..12).flat_map(|v| v.to_le_bytes()).collect::<Vec<_>>()).unwrap();
    std::fs::write(
        tmp("d.dat"),
        "ObjectFileName: d.raw\nTaggedFileName: ---\nResolution: 3 2 2\nSliceThickness: 1 1 2\nFormat: USHORT\n",
    )
    .unwrap();
    let v = load_volume(&tmp("d.dat"), None, None).unwrap();
    assert_eq!((v.dims(), v.spacing()), ([3, 2, 2], [1.0, 1.0, 2.0]));
    assert_eq!(values(&v)[11], 11.0);

    std::fs::write(tmp("r.raw"), [vec![7u8; 16], (0i16..12).flat_map(|v| (-v).to_be_bytes()).collect()].concat())
        .unwrap();
    std::fs::write(tmp("r.json"), r#"{"shape": [2, 2, 3], "dtype": "int16", "spacing": [1, 2, 3], "origin": [4, 5, 6], "endianness": "big", "header_offset": 16}"#).unwrap();
    for p in [tmp("r.json"), tmp("r.raw")] {
        let v = load_volume(&p, None, None).unwrap();
        assert_eq!((v.dims(), v.spacing(), v.origin()), ([3, 2, 2], [1.0, 2.0, 3.0], [4.0, 5.0, 6.0]));
        assert_eq!(values(&v)[11], -11.0);
    }
    let v = load_volume(&tmp("r.json"), Some([9.0; 3]), Some([0.0; 3])).unwrap();
    assert_eq!((v.spacing(), v.origin()), ([9.0; 3], [0.0; 3]));
    // Short data files: errors name the description the user opened, then the data file.
    std::fs::write(tmp("short.raw"), [0u8; 5]).unwrap();
    std::fs::write(tmp("short.json"), r#"{"shape": [2, 2, 3], "dtype": "int16", "file": "short.raw"}"#).unwrap();
    let e = err(&tmp("short.json"));
    assert!(e.contains("short.json → ") && e.contains("short.raw: "), "{e}");
    std::fs::write(tmp("short.dat"), "ObjectFileName: short.raw\nResolution: 3 2 2\nFormat: USHORT\n").unwrap();
    let e = err(&tmp("short.dat"));
    assert!(e.contains("short.dat → ") && e.contains("short.raw: "), "{e}");
    // Opened as the raw file itself (its sidecar beside it): named once.
    let e = err(&tmp("short.raw"));
    assert!(!e.contains(" → "), "{e}");
}

#[test]
fn bad_files_give_errors_naming_file_and_field() {
    let ok_header = "NRRD0004\ntype: uint16\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n\n";
    let data: Vec<u8> = vec![0; 16];
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("truncated.nrrd", nrrd_bytes(ok_header, &data[..10]), "truncated"),
        ("extra.nrrd", nrrd_bytes(ok_header, &[data.clone(), vec![1, 2]].concat()), "more voxel data"),
        ("gz-truncated.nrrd", nrrd_bytes(&ok_header.replace("raw", "gzip"), &gz(&data)[..12]), "data"),
        ("magic.nrrd", nrrd_bytes("NRRX0004\n", &data), "magic"),
        ("enc.nrrd", nrrd_bytes(&ok_header.replace("raw", "lz4"), &data), "encoding"),
        ("bz.nrrd", nrrd_bytes(&ok_header.replace("raw", "bzip2"), &data), "data"),
        ("type.nrrd", nrrd_bytes(&ok_header.replace("uint16", "quaternion"), &data), "type"),
        ("dim.nrrd", nrrd_bytes(&ok_header.replace("dimension: 3", "dimension: 4"), &data), "dimension"),
        ("sizes.nrrd", nrrd_bytes(&ok_header.replace("2 2 2", "2 2"), &data), "sizes"),
        ("huge.nrrd", nrrd_bytes(&ok_header.replace("2 2 2", "100000 100000 100000"), &data), "sizes"),
        ("overflow.nrrd", nrrd_bytes(&ok_header.replace("2 2 2", "18446744073709551615 4 4"), &data), "sizes"),
        (
            "oblique.nrrd",
            nrrd_bytes(&ok_header.replace("encoding", "space directions: (1,1,0) (0,1,0) (0,0,1)\nencoding"), &data),
            "oblique",
        ),
        ("missing-type.nrrd", nrrd_bytes("NRRD0004\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n\n", &data), "type"),
        ("flat.nrrd", nrrd_bytes(&ok_header.replace("2 2 2", "2 2 1"), &[0; 8]), "volume.shape"),
        (
            "nan.nrrd",
            nrrd_bytes(&ok_header.replace("uint16", "float"), &[f32::NAN.to_le_bytes(); 8].concat()),
            "all 8 values are NaN",
        ),
        (
            "inf.nrrd",
            nrrd_bytes(&ok_header.replace("uint16", "float"), &[f32::INFINITY.to_le_bytes(); 8].concat()),
            "not finite",
        ),
        ("bad.nii", vec![0u8; 400], "sizeof_hdr"),
        ("short.nii", vec![0u8; 100], "header"),
        ("trunc.nii", [nifti1([4, 4, 4], 2, 8, [1.0; 3], 0.0, 0.0, false), vec![0; 10]].concat(), "truncated"),
        ("complex.nii", [nifti1([2, 2, 2], 32, 64, [1.0; 3], 0.0, 0.0, false), vec![0; 64]].concat(), "datatype"),
        ("badpix.nii", [nifti1([2, 2, 2], 2, 8, [0.0, 1.0, 1.0], 0.0, 0.0, false), vec![0; 8]].concat(), "pixdim"),
        ("magic.cvol", vec![0u8; 70], "magic"),
        ("v.xyz", vec![0u8; 10], "unknown volume format"),
        ("missing.nrrd", vec![], ""),
    ];
    for (name, bytes, needle) in cases {
        let p = tmp(name);
        if name != "missing.nrrd" {
            std::fs::write(&p, &bytes).unwrap();
        } else {
            let _ = std::fs::remove_file(&p);
        }
        let e = err(&p);
        assert!(e.contains(name), "{name}: error does not name the file: {e}");
        assert!(e.contains(needle), "{name}: error does not mention {needle:?}: {e}");
    }
    assert!(matches!(load_volume(&tmp("missing.nrrd"), None, None), Err(IoError::Os { .. })));
}

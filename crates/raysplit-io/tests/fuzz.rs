//! Parser fuzzing: mutated headers and truncations of valid files of every format must give
//! an error or a volume, never a panic, a hang or an abort. Run longer with
//! `PROPTEST_CASES=20000 cargo test -p raysplit-io --test fuzz --release`.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use proptest::prelude::*;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("raysplit-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn seeds() -> Vec<(&'static str, Vec<u8>)> {
    let mut nrrd = b"NRRD0004\ntype: int16\ndimension: 3\nsizes: 2 3 2\nspace directions: (1,0,0) (0,2,0) (0,0,3)\nspace origin: (0,0,0)\nendian: little\nencoding: raw\n\n".to_vec();
    nrrd.extend((0..12i16).flat_map(|v| v.to_le_bytes()));
    let mut nii = vec![0u8; 352];
    nii[0..4].copy_from_slice(&348i32.to_le_bytes());
    for (i, v) in [3i16, 2, 3, 2, 1, 1, 1, 1].iter().enumerate() {
        nii[40 + 2 * i..42 + 2 * i].copy_from_slice(&v.to_le_bytes());
    }
    nii[70..72].copy_from_slice(&2i16.to_le_bytes());
    for i in 0..4 {
        nii[76 + 4 * i..80 + 4 * i].copy_from_slice(&1f32.to_le_bytes());
    }
    nii[108..112].copy_from_slice(&352f32.to_le_bytes());
    nii[344..348].copy_from_slice(b"n+1\0");
    nii.extend([5u8; 12]);
    let mut cvol = b"cvol".to_vec();
    for n in [2u64, 3, 2] {
        cvol.extend(n.to_le_bytes());
    }
    for s in [1f64; 3] {
        cvol.extend(s.to_le_bytes());
    }
    cvol.extend(0i32.to_le_bytes());
    cvol.extend([0u8; 8]);
    cvol.extend([1u8; 12]);
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    let h = "{'descr': '|u1', 'fortran_order': False, 'shape': (2, 3, 2), }";
    let mut h = h.to_string();
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    npy.extend((h.len() as u16).to_le_bytes());
    npy.extend(h.as_bytes());
    npy.extend([3u8; 12]);
    vec![("nrrd", nrrd), ("nii", nii), ("cvol", cvol), ("npy", npy)]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]
    #[test]
    fn mutated_files_never_panic(
        which in 0usize..4,
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..6),
        cut in any::<prop::sample::Index>(),
        truncate in any::<bool>(),
    ) {
        let (ext, mut bytes) = seeds().swap_remove(which);
        for (i, b) in edits {
            let k = i.index(bytes.len());
            bytes[k] = b;
        }
        if truncate {
            bytes.truncate(cut.index(bytes.len() + 1));
        }
        let p = tmp(&format!("case.{ext}"));
        std::fs::write(&p, &bytes).unwrap();
        let _ = raysplit_io::load_volume(&p, None, None);
    }

    #[test]
    fn mutated_nrrd_header_text_never_panics(line in 1usize..9, text in "[ -~]{0,40}") {
        let (_, bytes) = seeds().swap_remove(0);
        let head_len = bytes.windows(2).position(|w| w == b"\n\n").unwrap() + 2;
        let head = String::from_utf8(bytes[..head_len].to_vec()).unwrap();
        let mut lines: Vec<String> = head.lines().map(String::from).collect();
        if line < lines.len() {
            lines[line] = text;
        }
        let mut out = lines.join("\n").into_bytes();
        out.extend_from_slice(b"\n\n");
        out.extend_from_slice(&bytes[head_len..]);
        let p = tmp("text.nrrd");
        std::fs::write(&p, &out).unwrap();
        let _ = raysplit_io::load_volume(&p, None, None);
    }
}

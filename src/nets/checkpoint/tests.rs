//! Tests of `nets::checkpoint`.
use super::*;
use crate::nets::module::{Param, join};

struct Tiny<T> {
    w: Param<T>,
    b: Param<T>,
}
impl<T: Real> Tiny<T> {
    fn new(seed: f64) -> Self {
        Tiny {
            w: Param::new(Tensor::from_fn(&[2, 3], |i| T::from_f64(seed + i as f64 * 0.25))),
            b: Param::new(Tensor::from_fn(&[3], |i| T::from_f64(-seed - i as f64))),
        }
    }
}
impl<T: Real> Module<T> for Tiny<T> {
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param<T>)) {
        f(&join(prefix, "w"), &self.w);
        f(&join(prefix, "b"), &self.b);
    }
    fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param<T>)) {
        f(&join(prefix, "w"), &mut self.w);
        f(&join(prefix, "b"), &mut self.b);
    }
}

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("legged_rl_ck_{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn sample() -> Checkpoint {
    let mut ck = Checkpoint::new();
    ck.insert("a.f32", Tensor::<f32>::from_fn(&[2, 2], |i| i as f32 + 0.5));
    ck.insert("b.f64", Tensor::<f64>::from_fn(&[3], |i| 1.0 / (i as f64 + 3.0)));
    ck.insert("scalar", Tensor::<f64>::new(&[], vec![7.25]).unwrap());
    ck.insert("count", AnyTensor::i64_vec(vec![1, -2, i64::MAX]));
    ck.insert("blob", AnyTensor::u8_vec(vec![0, 255, 7]));
    ck.metadata = serde_json::json!({"iteration": 42, "rng": {"seed": 7, "word_pos": "123456789012345678901"}});
    ck
}

#[test]
fn round_trip_f32_f64_i64_and_metadata() {
    let p = dir().join("round_trip.safetensors");
    let ck = sample();
    ck.save(&p).unwrap();
    assert!(!p.with_extension("safetensors.tmp").exists());
    let back = Checkpoint::load(&p).unwrap();
    assert_eq!(back.source(), Some(p.as_path()));
    assert_eq!(back, ck);
    assert_eq!(back.real::<f64>("b.f64").unwrap().data()[1], 0.25);
    assert!(back.real::<f32>("b.f64").unwrap_err().to_string().contains("dtype F64"));
    assert_eq!(back.i64s("count").unwrap(), &[1, -2, i64::MAX]);
    assert_eq!(back.bytes("blob").unwrap(), &[0, 255, 7]);
    assert!(back.bytes("count").unwrap_err().to_string().contains("expected U8"));
    assert_eq!(Checkpoint::from_bytes(&ck.to_bytes().unwrap()).unwrap(), ck);
}

#[test]
fn save_replaces_the_previous_file() {
    let p = dir().join("replace.safetensors");
    sample().save(&p).unwrap();
    let mut ck = Checkpoint::new();
    ck.insert("only", Tensor::<f32>::ones(&[1]));
    ck.save(&p).unwrap();
    assert_eq!(Checkpoint::load(&p).unwrap().len(), 1);
    // A failing save (no such directory) leaves nothing behind and names the path.
    let bad = dir().join("no_such_dir").join("x.safetensors");
    let msg = ck.save(&bad).unwrap_err().to_string();
    assert!(msg.contains("no_such_dir"), "{msg}");
}

#[test]
fn module_round_trip_f32_and_f64() {
    fn check<T: Real>() {
        let src = Tiny::<T>::new(1.5);
        let mut ck = Checkpoint::new();
        ck.insert_module("actor", &src);
        assert!(ck.contains("actor.w") && ck.contains("actor.b"));
        let p = dir().join(format!("module_{}.safetensors", T::DTYPE));
        ck.save(&p).unwrap();
        let mut dst = Tiny::<T>::new(-4.0);
        Checkpoint::load(&p).unwrap().load_module("actor", &mut dst).unwrap();
        assert_eq!(dst.w.value, src.w.value);
        assert_eq!(dst.b.value, src.b.value);
    }
    check::<f32>();
    check::<f64>();
}

#[test]
fn load_module_reports_every_mismatch_and_changes_nothing() {
    let mut ck = Checkpoint::new();
    ck.insert("actor.w", Tensor::<f32>::zeros(&[3, 2])); // wrong shape
    ck.insert("actor.extra", Tensor::<f32>::zeros(&[1])); // unexpected
    ck.insert("critic.w", Tensor::<f32>::zeros(&[9])); // other prefix: ignored
    // actor.b missing
    let mut m = Tiny::<f32>::new(2.0);
    let before = (m.w.value.clone(), m.b.value.clone());
    let err = ck.load_module("actor", &mut m).unwrap_err();
    let Error::Mismatch { mismatches, .. } = &err else { panic!("{err}") };
    assert_eq!(mismatches.len(), 3, "{mismatches:?}");
    let msg = err.to_string();
    assert!(msg.contains("`actor.w`: wrong shape") && msg.contains("[3, 2]") && msg.contains("[2, 3]"), "{msg}");
    assert!(msg.contains("missing tensor `actor.b`"), "{msg}");
    assert!(msg.contains("unexpected tensor `actor.extra`"), "{msg}");
    assert!(!msg.contains("critic"), "{msg}");
    assert_eq!((m.w.value.clone(), m.b.value.clone()), before);

    // wrong dtype: an f64 checkpoint into an f32 module
    let mut ck = Checkpoint::new();
    ck.insert_module("actor", &Tiny::<f64>::new(0.0));
    let msg = ck.load_module("actor", &mut m).unwrap_err().to_string();
    assert!(msg.contains("`actor.w`: wrong dtype") && msg.contains("`actor.b`: wrong dtype"), "{msg}");
    assert_eq!(m.w.value, before.0);
}

fn load_err(bytes: &[u8], name: &str) -> String {
    let p = dir().join(name);
    std::fs::write(&p, bytes).unwrap();
    let msg = Checkpoint::load(&p).unwrap_err().to_string();
    assert!(msg.contains(name), "error does not name the file: {msg}");
    msg
}

#[test]
fn corrupt_files_are_errors_naming_the_file() {
    let good = sample().to_bytes().unwrap();
    let n = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
    // truncated at several points: inside the length, inside the header, inside the data
    for cut in [1, 7, 8, 9, n / 2, 8 + n, 8 + n + 3, good.len() - 1] {
        load_err(&good[..cut], &format!("trunc_{cut}.safetensors"));
    }
    load_err(&[], "empty.safetensors");
    load_err(b"PK\x03\x04 this is a zip file, not safetensors at all....", "garbage.safetensors");
    let mut trailing = good.clone();
    trailing.extend_from_slice(&[0; 8]);
    load_err(&trailing, "trailing.safetensors");
    // header length flipped / past EOF / huge
    for (i, len) in [(0, (n as u64) ^ 0x40), (1, good.len() as u64), (2, u64::MAX), (3, 0)].into_iter() {
        let mut b = good.clone();
        b[..8].copy_from_slice(&len.to_le_bytes());
        load_err(&b, &format!("hdrlen_{i}.safetensors"));
    }
    // bad JSON in the header
    let mut b = good.clone();
    b[8] = b'[';
    load_err(&b, "badjson.safetensors");
    // wrong offsets: shift the recorded offsets of one tensor
    let hdr = std::str::from_utf8(&good[8..8 + n]).unwrap();
    let bad_hdr = hdr.replacen("\"data_offsets\":[0,", "\"data_offsets\":[4,", 1);
    assert_ne!(hdr, bad_hdr);
    let mut b = good[..8].to_vec();
    b.extend_from_slice(bad_hdr.as_bytes());
    b.extend_from_slice(&good[8 + n..]);
    load_err(&b, "offsets.safetensors");
    // missing file
    let msg = Checkpoint::load(dir().join("does_not_exist.safetensors")).unwrap_err().to_string();
    assert!(msg.contains("does_not_exist.safetensors"), "{msg}");
}

#[test]
fn bad_metadata_json_and_unsupported_dtype_are_errors() {
    let raw = |dtype: Dtype, bytes: Vec<u8>| Raw { dtype, shape: &[2], bytes };
    let meta = HashMap::from([(METADATA_KEY.to_string(), "{not json".to_string())]);
    let b = safetensors::serialize([("x", raw(Dtype::F32, vec![0; 8]))], Some(meta)).unwrap();
    let msg = load_err(&b, "badmeta.safetensors");
    assert!(msg.contains("metadata `legged_rl`"), "{msg}");
    let b = safetensors::serialize([("h", raw(Dtype::BF16, vec![0; 4]))], None).unwrap();
    let msg = load_err(&b, "bf16.safetensors");
    assert!(msg.contains("`h`") && msg.contains("BF16"), "{msg}");
    // a foreign file without our metadata key loads with null metadata
    let b = safetensors::serialize([("x", raw(Dtype::F64, vec![0; 16]))], None).unwrap();
    let ck = Checkpoint::from_bytes(&b).unwrap();
    assert!(ck.metadata.is_null());
    assert_eq!(ck.real::<f64>("x").unwrap().shape(), &[2]);
}

#[test]
fn reserved_name_is_rejected_on_save() {
    let mut ck = Checkpoint::new();
    ck.insert("__metadata__", Tensor::<f32>::ones(&[1]));
    assert!(ck.save(dir().join("reserved.safetensors")).is_err());
}

//! Text mutations for the property tests of the file loaders (the scenario's here, the
//! sweep's in `swarm-sweep`): each edit replaces, inserts or deletes one byte with one
//! that makes TOML interesting (digits, signs, quotes, brackets, `inf`, `nan`, …).

/// `base` with `edits` applied in order: (position, operation, byte), each taken modulo
/// what is there.
pub fn mutate(base: &str, edits: &[(usize, u8, u8)]) -> String {
    let mut b = base.as_bytes().to_vec();
    for &(at, op, byte) in edits {
        if b.is_empty() {
            break;
        }
        let i = at % b.len();
        let c = b"0123456789.-+e\"[]=,\n #infa_xyz"[byte as usize % 30];
        match op % 3 {
            0 => b[i] = c,
            1 => b.insert(i, c),
            _ => {
                b.remove(i);
            }
        }
    }
    String::from_utf8_lossy(&b).into_owned()
}

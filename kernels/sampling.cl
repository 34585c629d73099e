// Random numbers: a counter-based hash of (pixel, sample, dimension, seed), so any sample can
// be regenerated without state and every device gives the same stream.
// requires: types.cl

// A 32-bit integer finaliser (lowbias32, Chris Wellons) with good avalanche.
inline uint hash_u32(uint x) {
    x ^= x >> 16;
    x *= 0x7feb352dU;
    x ^= x >> 15;
    x *= 0x846ca68bU;
    x ^= x >> 16;
    return x;
}

inline uint hash4(uint a, uint b, uint c, uint d) {
    return hash_u32(a ^ hash_u32(b ^ hash_u32(c ^ hash_u32(d))));
}

// Uniform float in [0, 1): the top 24 bits, so 1.0 is never returned.
inline float u32_to_unit(uint x) { return (float)(x >> 8) * (1.0f / 16777216.0f); }

inline float rand_unit(uint pixel, uint sample, uint dim, uint seed) {
    return u32_to_unit(hash4(pixel, sample, dim, seed));
}

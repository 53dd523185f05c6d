"""Independent ChaCha8 check of metagrain's random orientations (tests/geometry.rs).

Implements ChaCha8 from its specification (8 rounds, 64-bit block counter in
words 12-13, zero nonce), keyed with the seed in little-endian followed by 24
zero bytes, takes 64-bit outputs as (low word, high word) pairs and maps each
to theta = period * (x >> 11) * 2^-53. Prints, for seed 42 and N_lobe = 4
(period 90 degrees), the first three orientations in degrees.
Run: python3 tests/reference/chacha8_orientations.py
"""
import struct, math
def rotl(v,c): return ((v<<c)&0xffffffff)|(v>>(32-c))
def qr(x,a,b,c,d):
    x[a]=(x[a]+x[b])&0xffffffff; x[d]=rotl(x[d]^x[a],16)
    x[c]=(x[c]+x[d])&0xffffffff; x[b]=rotl(x[b]^x[c],12)
    x[a]=(x[a]+x[b])&0xffffffff; x[d]=rotl(x[d]^x[a],8)
    x[c]=(x[c]+x[d])&0xffffffff; x[b]=rotl(x[b]^x[c],7)
def block(key, counter):
    st=[0x61707865,0x3320646e,0x79622d32,0x6b206574]+list(struct.unpack('<8I',key))+[counter&0xffffffff,counter>>32,0,0]
    x=st[:]
    for _ in range(4):
        qr(x,0,4,8,12);qr(x,1,5,9,13);qr(x,2,6,10,14);qr(x,3,7,11,15)
        qr(x,0,5,10,15);qr(x,1,6,11,12);qr(x,2,7,8,13);qr(x,3,4,9,14)
    return [(x[i]+st[i])&0xffffffff for i in range(16)]
def u64s(seed,n):
    key=struct.pack('<Q',seed)+bytes(24); words=[]; c=0
    while len(words)<2*n: words+=block(key,c); c+=1
    return [words[2*i] | (words[2*i+1]<<32) for i in range(n)]
for x in u64s(42,3):
    print(repr(math.degrees((math.pi/2)*((x>>11)*2.0**-53))))

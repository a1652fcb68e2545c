/* The ceiling of a packet caller of Embree 4, for tools/bench.py stage `rays` (issue 18).

   A bare C loop over the same rays prt casts, with no Python, no numba and no thread
   pool: each packet is filled from the AoS ray arrays exactly as prt's kernel does
   (prt.geometry.embree._packet), then handed to rtcOccludedK / rtcIntersectK; K = 1
   calls rtcOccluded1 / rtcIntersect1 per ray, the interface embreex uses. One thread,
   the library embreex ships (dlopen, path on the command line), the scene built with
   the flags and build quality given. Its rate against prt's packet path on the same
   rays is how close prt's kernel gets to what Embree itself offers; its K = 8 rate
   against its K = 1 rate is the gain the packet API can give on these rays at all.

   usage: embree_ceiling LIB QUERY K FLAGS QUALITY REPEAT VERTS FACES ORIGINS DIRS
     QUERY   0 = occluded, 1 = intersect;  K in {1, 4, 8, 16}
     VERTS   float32 (V, 3), FACES uint32 (F, 3), ORIGINS/DIRS float32 (N, 3), raw files
   prints: "<rays> <best seconds> <best CPU seconds> <hits>" on one line.

   Layouts are Embree 4's rtcore_ray.h (SoA, one 32-bit word per lane and field):
   RTCRayK is 12 K words, RTCRayHitK 21 K (the hit's Ng, u, v, primID, geomID,
   instID[1], instPrimID[1] after the ray). */
#include <dlfcn.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef void *(*new_device_f)(const char *);
typedef void *(*new_scene_f)(void *);
typedef void *(*new_geometry_f)(void *, int);
typedef void *(*new_buffer_f)(void *, int, unsigned, int, size_t, size_t);
typedef void (*handle_f)(void *);
typedef unsigned (*attach_f)(void *, void *);
typedef void (*set_int_f)(void *, int);
typedef void (*packet_f)(const int *, void *, void *, void *);
typedef void (*single_f)(void *, void *, void *);

static void *lib;

static void *sym(const char *name) {
    void *p = dlsym(lib, name);
    if (!p) {
        fprintf(stderr, "embree_ceiling: the library has no symbol %s\n", name);
        exit(2);
    }
    return p;
}

static void *load(const char *path, size_t *words) {
    FILE *f = fopen(path, "rb");
    if (!f) {
        fprintf(stderr, "embree_ceiling: cannot open %s\n", path);
        exit(2);
    }
    fseek(f, 0, SEEK_END);
    long size = ftell(f);
    fseek(f, 0, SEEK_SET);
    void *buf = malloc(size > 0 ? size : 1);
    if (fread(buf, 1, size, f) != (size_t)size) exit(2);
    fclose(f);
    *words = size / 4;
    return buf;
}

static double clock_s(clockid_t id) {
    struct timespec t;
    clock_gettime(id, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc != 11) {
        fprintf(stderr, "usage: embree_ceiling LIB QUERY K FLAGS QUALITY REPEAT VERTS FACES ORIGINS DIRS\n");
        return 2;
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "embree_ceiling: %s\n", dlerror());
        return 2;
    }
    int intersect = atoi(argv[2]), K = atoi(argv[3]), flags = atoi(argv[4]);
    int quality = atoi(argv[5]), repeat = atoi(argv[6]);
    size_t nv, nf, no, nd;
    float *V = load(argv[7], &nv), *O = load(argv[9], &no), *D = load(argv[10], &nd);
    uint32_t *F = load(argv[8], &nf);
    size_t N = no / 3;

    void *dev = ((new_device_f)sym("rtcNewDevice"))("threads=1");
    void *scene = ((new_scene_f)sym("rtcNewScene"))(dev);
    void *geom = ((new_geometry_f)sym("rtcNewGeometry"))(dev, 0 /* TRIANGLE */);
    new_buffer_f new_buffer = (new_buffer_f)sym("rtcSetNewGeometryBuffer");
    memcpy(new_buffer(geom, 1 /* VERTEX */, 0, 0x9003 /* FLOAT3 */, 12, nv / 3), V, nv * 4);
    memcpy(new_buffer(geom, 0 /* INDEX */, 0, 0x5003 /* UINT3 */, 12, nf / 3), F, nf * 4);
    ((handle_f)sym("rtcCommitGeometry"))(geom);
    ((attach_f)sym("rtcAttachGeometry"))(scene, geom);
    ((handle_f)sym("rtcReleaseGeometry"))(geom);
    ((set_int_f)sym("rtcSetSceneFlags"))(scene, flags);
    ((set_int_f)sym("rtcSetSceneBuildQuality"))(scene, quality);
    ((handle_f)sym("rtcCommitScene"))(scene);

    char name[32];
    snprintf(name, sizeof name, "rtc%s%d", intersect ? "Intersect" : "Occluded", K);
    void *fn = sym(name);
    int lanes = K;
    /* 64-byte aligned, room for RTCRayHit16 (21 x 16 words; RTCRayHit is 24 words) */
    float *buf = aligned_alloc(64, 32 * 16 * sizeof(float));
    uint32_t *w = (uint32_t *)buf;
    int valid[16] __attribute__((aligned(64)));

    double best = INFINITY, best_cpu = INFINITY;
    long hits = 0;
    for (int rep = 0; rep < repeat; rep++) {
        double t0 = clock_s(CLOCK_MONOTONIC), c0 = clock_s(CLOCK_PROCESS_CPUTIME_ID);
        hits = 0;
        for (size_t s = 0; s < N; s += lanes) {
            for (int k = 0; k < lanes; k++) {
                size_t r = s + k < N ? s + k : N - 1;
                valid[k] = s + k < N ? -1 : 0;
                buf[k] = O[3 * r];
                buf[lanes + k] = O[3 * r + 1];
                buf[2 * lanes + k] = O[3 * r + 2];
                buf[3 * lanes + k] = 0.0f; /* tnear: origins are offset by the caller */
                buf[4 * lanes + k] = D[3 * r];
                buf[5 * lanes + k] = D[3 * r + 1];
                buf[6 * lanes + k] = D[3 * r + 2];
                buf[7 * lanes + k] = 0.0f;
                buf[8 * lanes + k] = INFINITY;
                w[9 * lanes + k] = 0xFFFFFFFFu;
                w[10 * lanes + k] = k;
                w[11 * lanes + k] = 0;
                if (intersect) w[18 * lanes + k] = 0xFFFFFFFFu; /* geomID */
            }
            if (K == 1)
                ((single_f)fn)(scene, buf, NULL);
            else
                ((packet_f)fn)(valid, scene, buf, NULL);
            for (int k = 0; k < lanes && s + k < N; k++)
                hits += intersect ? w[18 * lanes + k] != 0xFFFFFFFFu : buf[8 * lanes + k] == -INFINITY;
        }
        double t = clock_s(CLOCK_MONOTONIC) - t0, c = clock_s(CLOCK_PROCESS_CPUTIME_ID) - c0;
        best = t < best ? t : best;
        best_cpu = c < best_cpu ? c : best_cpu;
    }
    printf("%zu %.9f %.9f %ld\n", N, best, best_cpu, hits);
    return 0;
}

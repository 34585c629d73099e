// Camera rays. The pinhole camera is given by its eye point and the vectors from the eye to
// the image plane's top-left corner and along one pixel right and down (see clrender/camera.py).
// requires: types.cl

typedef struct {
    float4 eye;
    float4 corner;  // eye -> centre of the image plane's top-left corner (pixel 0, 0 edge)
    float4 du;      // one pixel to the right on the image plane
    float4 dv;      // one pixel down on the image plane
} Camera;

// Ray through image position (x + jx, y + jy) in pixels, jx, jy in [0, 1); (0.5, 0.5) is the
// pixel centre. Row 0 is the top of the image.
Ray camera_ray(const Camera* cam, float px, float py) {
    Ray r;
    r.o = cam->eye.xyz;
    r.d = normalize(cam->corner.xyz + px * cam->du.xyz + py * cam->dv.xyz);
    r.tmax = INFINITY;
    return r;
}

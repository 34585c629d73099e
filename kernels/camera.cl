// Camera rays: a pinhole, a thin lens (depth of field, slide 23) or parallel rays (orthographic,
// ORTHOGRAPHIC_CAMERA: corner, du, dv then span the image plane through the eye), optionally moving over the
// shutter interval (motion blur, slide 25). The camera is given at shutter open and close by its
// eye point and the vectors from the eye to the image plane (at distance 1 along the view) top-left
// corner and along one pixel right and down (see clrender/camera.py).
// requires: types.cl sampling.cl

typedef struct {
    float4 eye;     // shutter open; w: thin-lens aperture radius (0 = pinhole)
    float4 corner;  // eye -> the image plane's top-left corner; w: focus distance
    float4 du;      // one pixel to the right on the image plane
    float4 dv;      // one pixel down on the image plane
    float4 eye1;    // the same four at shutter close (equal to the first four when static)
    float4 corner1;
    float4 du1;
    float4 dv1;
} Camera;

// Ray through image position (px, py) in pixels ((x + 0.5, y + 0.5) is a pixel centre, row 0 the
// top of the image) at time t, leaving the lens at u_lens (ignored by a pinhole).
Ray camera_ray(const Camera* cam, float px, float py, float2 u_lens, float t) {
#ifdef STATIC_CAMERA  // the closing pose equals the opening one: mix(a, a, t) is a
    float3 eye = cam->eye.xyz, du = cam->du.xyz, dv = cam->dv.xyz;
    float3 d = cam->corner.xyz + px * du + py * dv;
#else
    float3 eye = mix(cam->eye.xyz, cam->eye1.xyz, t);
    float3 du = mix(cam->du.xyz, cam->du1.xyz, t);
    float3 dv = mix(cam->dv.xyz, cam->dv1.xyz, t);
    float3 d = mix(cam->corner.xyz, cam->corner1.xyz, t) + px * du + py * dv;
#endif
    Ray r;
    r.o = eye;
    r.tmax = INFINITY;
    r.time = t;
#ifdef ORTHOGRAPHIC_CAMERA
    // Parallel rays: from the point of the image plane (through the eye) along the view, which is
    // right x down.
    r.o = eye + d;
    r.d = normalize(cross(du, dv));
    return r;
#endif
    float aperture = cam->eye.w;
    if (aperture > 0.0f) {
        // Every ray through the lens meets the pinhole ray on the plane in focus.
        float focus = cam->corner.w;
        float3 in_focus = eye + focus * d;  // d has unit length along the viewing direction
        float2 disk = aperture * sample_concentric_disk(u_lens);
        r.o = eye + disk.x * normalize(du) - disk.y * normalize(dv);
        d = in_focus - r.o;
    }
    r.d = normalize(d);
    return r;
}

<?xml version="1.0"?>
<!-- scenes/cornell_caustic.toml as Mitsuba XML (benchmarks/bench_path.py): Mitsuba's cornell_box()
     with its two boxes replaced by a mirror sphere (back left) and a glass sphere (front right),
     max_depth 64. -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="256"/>
    <integrator type="path">
        <integer name="max_depth" value="64"/>
        <integer name="rr_depth" value="5"/>
    </integrator>
    <sensor type="perspective">
        <string name="fov_axis" value="smaller"/>
        <float name="fov" value="39.3077"/>
        <transform name="to_world">
            <lookat origin="0, 0, 3.9" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm"><integer name="width" value="$res"/><integer name="height" value="$res"/><rfilter type="box"/></film>
    </sensor>
    <bsdf type="diffuse" id="white"><rgb name="reflectance" value="0.885809, 0.698859, 0.666422"/></bsdf>
    <bsdf type="diffuse" id="green"><rgb name="reflectance" value="0.105421, 0.37798, 0.076425"/></bsdf>
    <bsdf type="diffuse" id="red"><rgb name="reflectance" value="0.570068, 0.0430135, 0.0443706"/></bsdf>
    <shape type="rectangle" id="light">
        <transform name="to_world"><matrix value="0.23 0.0 0.0 0.0 0.0 0.0 -0.19 0.99 0.0 0.19 0.0 0.01 0.0 0.0 0.0 1.0"/></transform>
        <ref id="white"/>
        <emitter type="area"><rgb name="radiance" value="18.387, 13.9873, 6.75357"/></emitter>
    </shape>
    <shape type="rectangle" id="floor">
        <transform name="to_world"><matrix value="1.0 0.0 0.0 0.0 0.0 0.0 1.0 -1.0 0.0 -1.0 0.0 0.0 0.0 0.0 0.0 1.0"/></transform>
        <ref id="white"/>
    </shape>
    <shape type="rectangle" id="ceiling">
        <transform name="to_world"><matrix value="1.0 0.0 0.0 0.0 0.0 0.0 -1.0 1.0 0.0 1.0 0.0 0.0 0.0 0.0 0.0 1.0"/></transform>
        <ref id="white"/>
    </shape>
    <shape type="rectangle" id="back">
        <transform name="to_world"><matrix value="1.0 0.0 0.0 0.0 0.0 1.0 0.0 0.0 0.0 0.0 1.0 -1.0 0.0 0.0 0.0 1.0"/></transform>
        <ref id="white"/>
    </shape>
    <shape type="rectangle" id="green-wall">
        <transform name="to_world"><matrix value="0.0 0.0 -1.0 1.0 0.0 1.0 0.0 0.0 1.0 0.0 0.0 0.0 0.0 0.0 0.0 1.0"/></transform>
        <ref id="green"/>
    </shape>
    <shape type="rectangle" id="red-wall">
        <transform name="to_world"><matrix value="0.0 0.0 1.0 -1.0 0.0 1.0 0.0 0.0 -1.0 0.0 0.0 0.0 0.0 0.0 0.0 1.0"/></transform>
        <ref id="red"/>
    </shape>
    <shape type="sphere" id="mirror-sphere">
        <point name="center" x="-0.42" y="-0.62" z="-0.3"/>
        <float name="radius" value="0.38"/>
        <bsdf type="conductor"><string name="material" value="none"/><rgb name="specular_reflectance" value="0.95"/></bsdf>
    </shape>
    <shape type="sphere" id="glass-sphere">
        <point name="center" x="0.42" y="-0.62" z="0.35"/>
        <float name="radius" value="0.38"/>
        <bsdf type="dielectric"><float name="int_ior" value="1.5"/><float name="ext_ior" value="1.0"/></bsdf>
    </shape>
</scene>

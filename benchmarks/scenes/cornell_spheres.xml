<?xml version="1.0"?>
<!-- benchmarks/bench_path.py's cornell_spheres: Mitsuba's cornell_box() (tests/data/mitsuba/
     cornell_box.xml) with its two boxes replaced by two white diffuse spheres, max_depth 8. -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="256"/>
    <integrator type="path">
        <integer name="max_depth" value="8"/>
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
    <shape type="sphere">
        <point name="center" x="-0.35" y="-0.6" z="-0.2"/><float name="radius" value="0.4"/>
        <ref id="white"/>
    </shape>
    <shape type="sphere">
        <point name="center" x="0.4" y="-0.7" z="0.35"/><float name="radius" value="0.3"/>
        <ref id="white"/>
    </shape>
</scene>

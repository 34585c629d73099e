<?xml version="1.0"?>
<!-- Mitsuba's shapes by transform: a disk, a cube, a cylinder and a sphere scaled and rotated,
     an area-lit rectangle and a directional light: references rendered by Mitsuba 3.9.1
     (benchmarks/mitsuba_references.py). -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="32"/>
    <integrator type="path">
        <integer name="max_depth" value="4"/>
    </integrator>
    <sensor type="perspective">
        <string name="fov_axis" value="y"/>
        <float name="fov" value="50"/>
        <transform name="to_world">
            <lookat origin="3, 2.5, 3" target="0, 0.3, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/><integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <emitter type="directional">
        <vector name="direction" x="-1" y="-2" z="-0.5"/>
        <rgb name="irradiance" value="2, 2, 1.8"/>
    </emitter>
    <bsdf type="diffuse" id="grey"><rgb name="reflectance" value="0.5"/></bsdf>
    <shape type="disk">
        <transform name="to_world"><scale value="2.5"/><rotate x="1" angle="-90"/></transform>
        <ref id="grey"/>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale x="0.4" y="0.3" z="0.5"/>
            <rotate y="1" angle="30"/>
            <translate x="-0.8" y="0.3" z="0.2"/>
        </transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.3, 0.2"/></bsdf>
    </shape>
    <shape type="cylinder">
        <float name="radius" value="0.3"/>
        <transform name="to_world"><rotate x="1" angle="-90"/><translate x="0.7" z="-0.5"/></transform>
        <bsdf type="twosided"><bsdf type="diffuse"><rgb name="reflectance" value="0.2, 0.6, 0.3"/></bsdf></bsdf>
    </shape>
    <shape type="sphere">
        <transform name="to_world"><scale value="0.35"/><translate x="0.5" y="0.35" z="0.9"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.3, 0.4, 0.8"/></bsdf>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.3"/><rotate x="1" angle="180"/><translate y="2"/></transform>
        <emitter type="area"><rgb name="radiance" value="6, 5, 4"/></emitter>
    </shape>
</scene>

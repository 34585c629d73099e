<?xml version="1.0"?>
<!-- Mitsuba's smooth plastic (linear and nonlinear, default and explicit iors, a tinted coat) on
     spheres over a diffuse floor, lit by an area light and a constant environment: references
     rendered by Mitsuba 3.9.1 (benchmarks/mitsuba_references.py). -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="32"/>
    <integrator type="path">
        <integer name="max_depth" value="6"/>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="0, 1.5, 4.5" target="0, 0.5, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/><integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <emitter type="constant">
        <rgb name="radiance" value="0.3, 0.35, 0.4"/>
    </emitter>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.6"/><rotate x="1" angle="90"/><translate x="0.5" y="2.5" z="0.5"/></transform>
        <emitter type="area"><rgb name="radiance" value="8, 7.5, 7"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="3"/><rotate x="1" angle="-90"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.5"/></bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="-1.0" y="0.5" z="0"/>
        <float name="radius" value="0.5"/>
        <bsdf type="plastic">
            <rgb name="diffuse_reflectance" value="0.8, 0.2, 0.1"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="0.1" y="0.5" z="-0.3"/>
        <float name="radius" value="0.5"/>
        <bsdf type="plastic">
            <rgb name="diffuse_reflectance" value="0.1, 0.3, 0.9"/>
            <float name="int_ior" value="1.9"/>
            <boolean name="nonlinear" value="true"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="1.1" y="0.4" z="0.4"/>
        <float name="radius" value="0.4"/>
        <bsdf type="plastic">
            <rgb name="diffuse_reflectance" value="0.6, 0.6, 0.2"/>
            <rgb name="specular_reflectance" value="0.5, 0.8, 1.0"/>
        </bsdf>
    </shape>
</scene>

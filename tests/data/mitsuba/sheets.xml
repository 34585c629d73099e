<?xml version="1.0"?>
<!-- A thin dielectric pane, a masked (half-opaque) diffuse card, a rough Beckmann dielectric sphere
     and a spot light beside a constant environment: references rendered by Mitsuba 3.9.1
     (benchmarks/mitsuba_references.py). -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="32"/>
    <integrator type="path">
        <integer name="max_depth" value="8"/>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world">
            <lookat origin="0.3, 1.4, 4.5" target="0, 0.5, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/><integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <emitter type="constant">
        <rgb name="radiance" value="0.2, 0.25, 0.3"/>
    </emitter>
    <emitter type="spot">
        <transform name="to_world">
            <lookat origin="1.5, 3.2, 1.5" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <rgb name="intensity" value="30, 28, 24"/>
        <float name="cutoff_angle" value="25"/>
        <float name="beam_width" value="12"/>
    </emitter>
    <shape type="rectangle">
        <transform name="to_world"><scale value="3"/><rotate x="1" angle="-90"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.55, 0.5"/></bsdf>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale x="0.6" y="0.5" z="1"/><rotate y="1" angle="20"/><translate x="-0.9" y="0.5" z="0.6"/></transform>
        <bsdf type="thindielectric">
            <float name="int_ior" value="1.5"/>
        </bsdf>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale x="0.5" y="0.45" z="1"/><rotate y="1" angle="-25"/><translate x="0.9" y="0.45" z="0.7"/></transform>
        <bsdf type="mask">
            <float name="opacity" value="0.4"/>
            <bsdf type="twosided">
                <bsdf type="diffuse"><rgb name="reflectance" value="0.8, 0.2, 0.2"/></bsdf>
            </bsdf>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="0.0" y="0.45" z="-0.4"/>
        <float name="radius" value="0.45"/>
        <bsdf type="roughdielectric">
            <float name="alpha" value="0.15"/>
            <float name="int_ior" value="1.5"/>
        </bsdf>
    </shape>
</scene>

<?xml version="1.0"?>
<!-- Named and explicit conductors (Au rough with the default Beckmann distribution, Cu smooth,
     eta/k given with GGX), rough plastics (default Beckmann; GGX nonlinear) and a blend of diffuse
     and rough aluminium over a diffuse floor,
     lit by an area light and a constant environment: references rendered by Mitsuba 3.9.1
     (benchmarks/mitsuba_references.py). -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="32"/>
    <integrator type="path">
        <integer name="max_depth" value="6"/>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="42"/>
        <transform name="to_world">
            <lookat origin="0, 1.6, 4.6" target="0, 0.45, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/><integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <emitter type="constant">
        <rgb name="radiance" value="0.35, 0.4, 0.45"/>
    </emitter>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.7"/><rotate x="1" angle="90"/><translate x="-0.4" y="2.6" z="0.8"/></transform>
        <emitter type="area"><rgb name="radiance" value="7, 6.5, 6"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="3"/><rotate x="1" angle="-90"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.45, 0.5, 0.55"/></bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="-1.3" y="0.42" z="0"/>
        <float name="radius" value="0.42"/>
        <bsdf type="roughconductor">
            <string name="material" value="Au"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="-0.4" y="0.42" z="-0.5"/>
        <float name="radius" value="0.42"/>
        <bsdf type="conductor">
            <string name="material" value="Cu"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="0.45" y="0.42" z="0.1"/>
        <float name="radius" value="0.42"/>
        <bsdf type="roughconductor">
            <string name="distribution" value="ggx"/>
            <float name="alpha" value="0.3"/>
            <rgb name="eta" value="0.2, 0.9, 1.1"/>
            <rgb name="k" value="3.9, 2.4, 2.1"/>
            <rgb name="specular_reflectance" value="0.9, 0.9, 0.8"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="1.35" y="0.42" z="0.4"/>
        <float name="radius" value="0.42"/>
        <bsdf type="roughplastic">
            <rgb name="diffuse_reflectance" value="0.1, 0.35, 0.8"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="0.0" y="0.3" z="1.1"/>
        <float name="radius" value="0.3"/>
        <bsdf type="roughplastic">
            <string name="distribution" value="ggx"/>
            <float name="alpha" value="0.35"/>
            <float name="int_ior" value="1.7"/>
            <boolean name="nonlinear" value="true"/>
            <rgb name="diffuse_reflectance" value="0.8, 0.5, 0.1"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="-0.9" y="0.25" z="1.0"/>
        <float name="radius" value="0.25"/>
        <bsdf type="blendbsdf">
            <float name="weight" value="0.35"/>
            <bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.2, 0.3"/></bsdf>
            <bsdf type="roughconductor">
                <string name="material" value="Al"/>
                <string name="distribution" value="ggx"/>
                <float name="alpha" value="0.2"/>
            </bsdf>
        </bsdf>
    </shape>
</scene>

<?xml version="1.0"?>
<!-- Anisotropic microfacets (alpha_u along a shape's dp/du, alpha_v along dp/dv): a brushed silver
     sphere (GGX), a Beckmann plate (a rectangle, its tangent its first axis) and an anisotropic rough
     glass sphere, under an area light and a constant environment: references rendered by Mitsuba 3.9.1 (benchmarks/mitsuba_references.py). -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="32"/>
    <integrator type="path">
        <integer name="max_depth" value="6"/>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="42"/>
        <transform name="to_world">
            <lookat origin="0, 1.8, 4.4" target="0, 0.4, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/><integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <emitter type="constant">
        <rgb name="radiance" value="0.3, 0.32, 0.36"/>
    </emitter>
    <shape type="rectangle">
        <transform name="to_world"><scale x="1.2" y="0.3" z="1"/><rotate x="1" angle="90"/><translate x="0.2" y="2.4" z="0.4"/></transform>
        <emitter type="area"><rgb name="radiance" value="9, 8.5, 8"/></emitter>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="3"/><rotate x="1" angle="-90"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.4, 0.45, 0.5"/></bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="-1.0" y="0.5" z="0"/>
        <float name="radius" value="0.5"/>
        <bsdf type="roughconductor">
            <string name="material" value="Ag"/>
            <string name="distribution" value="ggx"/>
            <float name="alpha_u" value="0.05"/>
            <float name="alpha_v" value="0.4"/>
        </bsdf>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale x="0.5" y="0.45" z="1"/><rotate y="1" angle="-30"/><translate x="0.9" y="0.45" z="-0.3"/></transform>
        <bsdf type="twosided">
            <bsdf type="roughconductor">
                <float name="alpha_u" value="0.35"/>
                <float name="alpha_v" value="0.06"/>
                <rgb name="specular_reflectance" value="0.9, 0.75, 0.5"/>
            </bsdf>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="0.15" y="0.35" z="0.6"/>
        <float name="radius" value="0.35"/>
        <bsdf type="roughdielectric">
            <string name="distribution" value="ggx"/>
            <float name="alpha_u" value="0.05"/>
            <float name="alpha_v" value="0.3"/>
            <float name="int_ior" value="1.5"/>
        </bsdf>
    </shape>
</scene>

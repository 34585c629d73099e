<?xml version="1.0"?>
<!-- materials.xml seen by an orthographic sensor (its to_world scaling the view unevenly) through
     a cropped film, its path integrator hiding emitters (the constant environment) from the camera: references rendered by Mitsuba 3.9.1 (benchmarks/mitsuba_references.py). -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="32"/>
    <integrator type="path">
        <integer name="max_depth" value="6"/>
        <boolean name="hide_emitters" value="true"/>
    </integrator>
    <sensor type="orthographic">
        <transform name="to_world">
            <scale x="2.2" y="1.6"/><lookat origin="0.3, 1.5, 4" target="0, 0.4, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/><integer name="height" value="$res"/>
            <rfilter type="box"/>
            <integer name="crop_offset_x" value="3"/><integer name="crop_offset_y" value="4"/>
            <integer name="crop_width" value="26"/><integer name="crop_height" value="24"/>
        </film>
    </sensor>
    <emitter type="point">
        <point name="position" x="1.5" y="3" z="2"/>
        <rgb name="intensity" value="12, 11, 10"/>
    </emitter>
    <emitter type="constant">
        <rgb name="radiance" value="0.15, 0.2, 0.3"/>
    </emitter>
    <shape type="rectangle">
        <transform name="to_world">
            <scale value="3"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <bsdf type="twosided">
            <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.55, 0.5"/></bsdf>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="-0.9" y="0.5" z="0"/>
        <float name="radius" value="0.5"/>
        <bsdf type="dielectric">
            <string name="int_ior" value="bk7"/>
            <string name="ext_ior" value="air"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="0.2" y="0.45" z="-0.6"/>
        <float name="radius" value="0.45"/>
        <bsdf type="conductor">
            <string name="material" value="none"/>
            <rgb name="specular_reflectance" value="0.9, 0.8, 0.6"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="1.0" y="0.35" z="0.5"/>
        <float name="radius" value="0.35"/>
        <bsdf type="roughconductor">
            <string name="material" value="none"/>
            <string name="distribution" value="ggx"/>
            <float name="alpha" value="0.2"/>
            <rgb name="specular_reflectance" value="0.5, 0.7, 0.9"/>
        </bsdf>
    </shape>
</scene>

<scene version="3.0.0">
    <path value="../../common"/>

	<bsdf type="roughdielectric" id="object_bsdf">
        <string name="distribution" value="beckmann"/>
        <float name="alpha" value="0.1"/>
        <string name="int_ior" value="bk7"/>
        <string name="ext_ior" value="air"/>
    </bsdf>

    <include filename="include/matpreview.xml"/>
</scene>
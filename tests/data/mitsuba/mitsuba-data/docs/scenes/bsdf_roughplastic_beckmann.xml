<scene version="3.0.0">
    <path value="../../common"/>

    <bsdf type="roughplastic" id="object_bsdf">
        <string name="distribution" value="beckmann"/>
        <float name="alpha" value="0.1"/>
        <rgb name="diffuse_reflectance" value="0"/>
	</bsdf>

    <include filename="include/matpreview.xml"/>
</scene>
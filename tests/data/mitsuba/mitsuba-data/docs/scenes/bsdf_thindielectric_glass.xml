<scene version="3.0.0">
    <path value="../../common"/>

	<bsdf type="thindielectric" id="object_bsdf">
        <string name="int_ior" value="water"/>
        <string name="ext_ior" value="air"/>
	</bsdf>

    <include filename="include/matpreview.xml"/>
</scene>
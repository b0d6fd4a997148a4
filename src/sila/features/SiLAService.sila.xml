<?xml version="1.0" encoding="utf-8"?>
<Feature xmlns="http://www.sila-standard.org" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" SiLA2Version="1.1" FeatureVersion="1.0" MaturityLevel="Normative" Originator="org.silastandard" Category="core" xsi:schemaLocation="http://www.sila-standard.org https://gitlab.com/SiLA2/sila_base/raw/master/schema/FeatureDefinition.xsd">
  <Identifier>SiLAService</Identifier>
  <DisplayName>SiLA Service</DisplayName>
  <Description>Every SiLA Server implements this Feature. It tells a client which Features the server implements and who the server is: its name, type, description, vendor, version and UUID. Nothing done through it affects any other Feature.</Description>
  <Command>
    <Identifier>GetFeatureDefinition</Identifier>
    <DisplayName>Get Feature Definition</DisplayName>
    <Description>The Feature Definition of an implemented Feature, by its fully qualified Feature Identifier. It has no preconditions and may be called at any time.</Description>
    <Observable>No</Observable>
    <Parameter>
      <Identifier>FeatureIdentifier</Identifier>
      <DisplayName>Feature Identifier</DisplayName>
      <Description>The fully qualified Identifier of the Feature whose Definition is wanted.</Description>
      <DataType>
        <Constrained>
          <DataType>
            <Basic>String</Basic>
          </DataType>
          <Constraints>
            <FullyQualifiedIdentifier>FeatureIdentifier</FullyQualifiedIdentifier>
          </Constraints>
        </Constrained>
      </DataType>
    </Parameter>
    <Response>
      <Identifier>FeatureDefinition</Identifier>
      <DisplayName>Feature Definition</DisplayName>
      <Description>The Feature Definition as XML, valid against the Feature Definition Schema.</Description>
      <DataType>
        <Constrained>
          <DataType>
            <Basic>String</Basic>
          </DataType>
          <Constraints>
            <Schema>
              <Type>Xml</Type>
              <Url>https://gitlab.com/SiLA2/sila_base/raw/master/schema/FeatureDefinition.xsd</Url>
            </Schema>
          </Constraints>
        </Constrained>
      </DataType>
    </Response>
    <DefinedExecutionErrors>
      <Identifier>UnimplementedFeature</Identifier>
    </DefinedExecutionErrors>
  </Command>
  <Command>
    <Identifier>SetServerName</Identifier>
    <DisplayName>Set Server Name</DisplayName>
    <Description>Gives the server the human readable name its Server Name Property then reports. It has no preconditions and may be called at any time.</Description>
    <Observable>No</Observable>
    <Parameter>
      <Identifier>ServerName</Identifier>
      <DisplayName>Server Name</DisplayName>
      <Description>The human readable name to give the server.</Description>
      <DataType>
        <Constrained>
          <DataType>
            <Basic>String</Basic>
          </DataType>
          <Constraints>
            <MaximalLength>255</MaximalLength>
          </Constraints>
        </Constrained>
      </DataType>
    </Parameter>
  </Command>
  <DefinedExecutionError>
    <Identifier>UnimplementedFeature</Identifier>
    <DisplayName>Unimplemented Feature</DisplayName>
    <Description>The server does not implement the Feature the given Identifier names.</Description>
  </DefinedExecutionError>
  <Property>
    <Identifier>ServerName</Identifier>
    <DisplayName>Server Name</DisplayName>
    <Description>The server's human readable name, as Set Server Name last set it.</Description>
    <Observable>No</Observable>
    <DataType>
      <Constrained>
        <DataType>
          <Basic>String</Basic>
        </DataType>
        <Constraints>
          <MaximalLength>255</MaximalLength>
        </Constraints>
      </Constrained>
    </DataType>
  </Property>
  <Property>
    <Identifier>ServerType</Identifier>
    <DisplayName>Server Type</DisplayName>
    <Description>The type of this server, for a device its model. The implementer chooses it; it need not be unique.</Description>
    <Observable>No</Observable>
    <DataType>
      <Constrained>
        <DataType>
          <Basic>String</Basic>
        </DataType>
        <Constraints>
          <Pattern>[A-Z][a-zA-Z0-9]*</Pattern>
        </Constraints>
      </Constrained>
    </DataType>
  </Property>
  <Property>
    <Identifier>ServerUUID</Identifier>
    <DisplayName>Server UUID</DisplayName>
    <Description>The identifier that tells this server from every other. It is made once and never changes.</Description>
    <Observable>No</Observable>
    <DataType>
      <Constrained>
        <DataType>
          <Basic>String</Basic>
        </DataType>
        <Constraints>
          <Length>36</Length>
          <Pattern>[0-9a-f]{8}\-[0-9a-f]{4}\-[0-9a-f]{4}\-[0-9a-f]{4}\-[0-9a-f]{12}</Pattern>
        </Constraints>
      </Constrained>
    </DataType>
  </Property>
  <Property>
    <Identifier>ServerDescription</Identifier>
    <DisplayName>Server Description</DisplayName>
    <Description>What this server is for and what it does.</Description>
    <Observable>No</Observable>
    <DataType>
      <Basic>String</Basic>
    </DataType>
  </Property>
  <Property>
    <Identifier>ServerVersion</Identifier>
    <DisplayName>Server Version</DisplayName>
    <Description>The server's version: a Major and a Minor number (e.g. 1.0), optionally a Patch number, optionally followed by an underscore and any text.</Description>
    <Observable>No</Observable>
    <DataType>
      <Constrained>
        <DataType>
          <Basic>String</Basic>
        </DataType>
        <Constraints>
          <Pattern>(0|[1-9][0-9]*)\.(0|[1-9][0-9]*)(\.(0|[1-9][0-9]*))?(_[_a-zA-Z0-9]+)?</Pattern>
        </Constraints>
      </Constrained>
    </DataType>
  </Property>
  <Property>
    <Identifier>ServerVendorURL</Identifier>
    <DisplayName>Server Vendor URL</DisplayName>
    <Description>The web site of the server's vendor or product (a URL as RFC 1738 defines it).</Description>
    <Observable>No</Observable>
    <DataType>
      <Constrained>
        <DataType>
          <Basic>String</Basic>
        </DataType>
        <Constraints>
          <Pattern>https?://.+</Pattern>
        </Constraints>
      </Constrained>
    </DataType>
  </Property>
  <Property>
    <Identifier>ImplementedFeatures</Identifier>
    <DisplayName>Implemented Features</DisplayName>
    <Description>The fully qualified Identifiers of every Feature this server implements. The list stays the same for the server's lifetime.</Description>
    <Observable>No</Observable>
    <DataType>
      <List>
        <DataType>
          <Constrained>
            <DataType>
              <Basic>String</Basic>
            </DataType>
            <Constraints>
              <FullyQualifiedIdentifier>FeatureIdentifier</FullyQualifiedIdentifier>
            </Constraints>
          </Constrained>
        </DataType>
      </List>
    </DataType>
  </Property>
</Feature>
